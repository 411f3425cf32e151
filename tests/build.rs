//! Tells the end-to-end tests what this machine can run: without `qemu-system-arm` or the
//! `thumbv7em-none-eabihf` standard library, the firmware test is marked ignored (so the test
//! output says it did not run, and why) instead of passing without running.

use std::path::PathBuf;
use std::process::Command;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(slk_no_qemu)");
    println!("cargo::rustc-check-cfg=cfg(slk_no_thumb_target)");
    println!("cargo::rerun-if-env-changed=PATH");
    println!("cargo::rerun-if-changed=build.rs");
    // A path that does not exist makes cargo run this script again at the next build, so a
    // QEMU or a target installed later is seen; one that exists is watched for changes.
    for dir in std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()) {
        println!("cargo::rerun-if-changed={}", dir.join("qemu-system-arm").display());
    }
    let qemu = Command::new("qemu-system-arm").arg("--version").output().is_ok_and(|o| o.status.success());
    if !qemu {
        println!("cargo::rustc-cfg=slk_no_qemu");
    }
    // The target's standard library sits under the sysroot once `rustup target add` ran.
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let sysroot = Command::new(rustc)
        .args(["--print", "sysroot"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()));
    let target = sysroot.map(|s| s.join("lib/rustlib/thumbv7em-none-eabihf"));
    if let Some(t) = &target {
        println!("cargo::rerun-if-changed={}", t.display());
    }
    let thumb = target.is_some_and(|t| t.is_dir());
    if !thumb {
        println!("cargo::rustc-cfg=slk_no_thumb_target");
    }
}
