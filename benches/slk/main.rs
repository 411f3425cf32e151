//! Criterion benchmarks of slk's public APIs; `cargo bench -p slk-benches` runs them all.

use criterion::{criterion_group, criterion_main};

mod channel;
mod core;
mod sim;

criterion_group!(benches, sim::bench, channel::bench, core::bench);
criterion_main!(benches);
