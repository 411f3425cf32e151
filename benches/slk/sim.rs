//! Plant simulation: one RK4 step and one 252-state rule-following trajectory.

use std::hint::black_box;

use criterion::{Criterion, Throughput};
use slk_sim::{Scenario, stream_rng};

pub fn bench(c: &mut Criterion) {
    let s = Scenario::paper(1).unwrap();
    let rf = s.rule_follower().unwrap();
    let mut g = c.benchmark_group("sim");
    g.throughput(Throughput::Elements(1));
    g.bench_function("rk4_step", |b| {
        // From a typical state each time: iterating one state under a constant force would
        // spin the pole up without bound and time something no episode does.
        let x = [0.1, -0.2, 0.05, 0.3];
        b.iter(|| rf.plant.step(black_box(&x), black_box(0.3)))
    });
    g.bench_function("rk4_step_swinging", |b| {
        // A pole far from upright takes the trigonometric range reduction.
        let x = [0.1, -0.2, 2.5, 3.0];
        b.iter(|| rf.plant.step(black_box(&x), black_box(0.3)))
    });
    g.throughput(Throughput::Elements(s.steps as u64));
    g.bench_function("rk4_chain_251", |b| {
        // Dependent steps, as in an episode: each waits for the last (latency, not throughput).
        b.iter(|| {
            let mut x = black_box([0.5, 0.0, 0.05, 0.0]);
            for _ in 0..s.steps {
                x = rf.plant.step(&x, rf.lqr.control(&x));
            }
            x
        })
    });
    g.bench_function("trajectory_252", |b| {
        let mut rng = stream_rng(0, 0);
        b.iter(|| rf.episode(black_box([0.5, 0.0, 0.05, 0.0]), true, &mut rng).unwrap())
    });
    g.finish();
}
