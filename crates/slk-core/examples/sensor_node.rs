//! A firmware-like sensor node: the model is embedded in the binary, and the loop reads a state,
//! encodes it, frames the latent with a sequence number and CRC, and hands the bytes to a radio.
//!
//! `cargo run -p slk-core --example sensor_node`
//!
//! Everything inside the loop uses fixed buffers; a counting allocator proves the loop makes no
//! heap allocation. The embedded model is made by `examples/make_sensor_model.rs`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use slk_core::Model;
use slk_core::packet::{MAX_FRAME_LEN, write_latent_frame};

/// The model, embedded at build time as on a microcontroller's flash.
static MODEL_BYTES: &[u8] = include_bytes!("../models/sensor_d2.slk");

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which we pass on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Stands in for the sensor: a cart-pole-like damped motion, sampled every 0.1 s.
fn read_sensor(k: u32) -> [f32; 4] {
    let t = k as f32 * 0.1;
    let decay = (-0.3 * t).exp();
    [
        decay * (0.8 * t).cos(),
        -decay * 0.8 * (0.8 * t).sin(),
        0.03 * decay * (2.0 * t).sin(),
        0.06 * decay * (2.0 * t).cos(),
    ]
}

/// Stands in for the radio: counts frames and bytes, keeps a checksum of what went out.
#[derive(Default)]
struct Radio {
    frames: u32,
    bytes: usize,
    xor: u8,
}

impl Radio {
    fn send(&mut self, frame: &[u8]) {
        self.frames += 1;
        self.bytes += frame.len();
        self.xor ^= frame.iter().fold(0, |a, b| a ^ b);
    }
}

fn main() {
    let model = match Model::from_bytes(MODEL_BYTES) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("embedded model rejected: {e}");
            std::process::exit(1);
        }
    };
    let d = model.dims().d;
    let mut radio = Radio::default();
    let mut z = [0f32; 16];
    let mut frame = [0u8; MAX_FRAME_LEN];
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut failures = 0u32;
    for k in 0..252u32 {
        let x = read_sensor(k);
        let sent = model
            .encode(&x, &mut z[..d])
            .ok()
            .and_then(|()| write_latent_frame(k as u16, &z[..d], &mut frame).ok());
        match sent {
            Some(n) => radio.send(&frame[..n]),
            None => failures += 1,
        }
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    println!(
        "sent {} latent frames ({} bytes: {} per frame for d = {d}; the full state in the same frame takes {}), {} failures",
        radio.frames,
        radio.bytes,
        radio.bytes / radio.frames.max(1) as usize,
        slk_core::packet::FRAME_OVERHEAD + 4 * model.dims().p,
        failures
    );
    println!("heap allocations inside the loop: {allocations}; frame checksum {:#04x}", radio.xor);
    if allocations != 0 || failures != 0 {
        std::process::exit(1);
    }
}
