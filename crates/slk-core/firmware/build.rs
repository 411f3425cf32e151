//! Puts memory.x where the linker finds it, and the model chosen at build time (the
//! `SLK_MODEL` path, default the committed sensor model) into the binary's flash.

use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x beside build.rs");
    let model = std::env::var("SLK_MODEL").unwrap_or_else(|_| "../models/sensor_d2.slk".into());
    std::fs::copy(&model, out.join("model.slk")).unwrap_or_else(|e| panic!("SLK_MODEL={model}: {e}"));
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed={model}");
    println!("cargo:rerun-if-env-changed=SLK_MODEL");
}
