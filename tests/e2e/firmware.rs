//! slk-core on a Cortex-M4F: the firmware of `crates/slk-core/firmware` (the committed model in
//! flash, 64 fixed states encoded and framed) runs under QEMU's `mps2-an386` board, and every
//! byte it prints equals what the host computes with the same model and states.

use std::path::PathBuf;
use std::process::Command;

use slk_core::Model;
use slk_core::packet::{MAX_FRAME_LEN, write_latent_frame};

/// The firmware's state list (`firmware/src/main.rs`), repeated here on purpose: the test is
/// that the same arithmetic gives the same bits on both sides.
fn state(k: u16, n: u16) -> [f32; 4] {
    let t = f32::from(k) / f32::from(n);
    [2.0 * t - 1.0, 0.5 - t, 0.1 * t - 0.05, 0.2 * (0.5 - t) * t]
}

fn have(cmd: &str, arg: &str) -> bool {
    Command::new(cmd).arg(arg).output().is_ok_and(|o| o.status.success())
}

#[test]
#[cfg_attr(slk_no_qemu, ignore = "skipped: qemu-system-arm is not installed here (.ci/run installs it)")]
#[cfg_attr(
    slk_no_thumb_target,
    ignore = "skipped: the thumbv7em-none-eabihf target is not installed (rustup target add thumbv7em-none-eabihf)"
)]
fn the_firmware_under_qemu_frames_the_same_bytes_as_the_host() {
    assert!(have("qemu-system-arm", "--version"), "qemu-system-arm went missing after the build");
    let fw = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../crates/slk-core/firmware");
    let build = Command::new(env!("CARGO"))
        .current_dir(&fw)
        .args(["build", "--release", "--locked"])
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&build.stderr);
    assert!(build.status.success(), "firmware build failed:\n{stderr}");
    let elf = fw.join("target/thumbv7em-none-eabihf/release/slk-firmware");
    let run = Command::new("timeout")
        .args(["60", "qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native", "-icount", "shift=0", "-kernel"])
        .arg(&elf)
        .output()
        .unwrap();
    assert!(run.status.success(), "QEMU: {:?}\n{}", run.status, String::from_utf8_lossy(&run.stderr));
    let out = String::from_utf8(run.stdout).unwrap();
    let lines: Vec<&str> = out.lines().map(str::trim_end).collect();
    assert_eq!(lines.last(), Some(&"done 64"), "{out}");
    // The host, with the same model file and states.
    let model = Model::from_bytes(include_bytes!("../../crates/slk-core/models/sensor_d2.slk")).unwrap();
    let d = model.dims().d;
    let (mut z, mut frame) = ([0f32; 16], [0u8; MAX_FRAME_LEN]);
    for k in 0..64u16 {
        model.encode(&state(k, 64), &mut z[..d]).unwrap();
        let n = write_latent_frame(k, &z[..d], &mut frame).unwrap();
        let hex: String = frame[..n].iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(lines[usize::from(k)], hex, "frame {k}");
    }
    let ticks: u64 =
        lines[64].strip_prefix("ticks ").and_then(|s| s.split(' ').next()).unwrap().parse().unwrap();
    assert!(ticks > 0);
    eprintln!(
        "firmware: 64 frames byte-identical to the host; 64 encodes took {ticks} SysTick ticks under -icount shift=0 (≈ {} instructions an encode at 40 a tick)",
        ticks * 40 / 64
    );
}
