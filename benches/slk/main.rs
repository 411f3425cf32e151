//! Criterion benchmarks of slk's public APIs; `cargo bench -p slk-benches` runs them all.

use criterion::{criterion_group, criterion_main};

mod channel;
mod core;
mod fleet;
mod sim;
mod stl;
mod train;

criterion_group!(benches, sim::bench, channel::bench, core::bench, stl::bench, train::bench, fleet::bench);
criterion_main!(benches);
