//! slk-core: one encode + predict + decode step, a 50-step latent rollout, and an MPC step.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput};
use slk_core::Dims;
use slk_core::mpc::{Mpc, MpcConfig, QpForm};
use slk_core::testing::random_model;
use slk_sim::{Scenario, stream_rng};

pub fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("core");
    for d in [2usize, 4] {
        let model = random_model(Dims { p: 4, q: 1, d, h1: 32 }, false, 1);
        let x = [0.3f32, -0.1, 0.04, 0.2];
        g.throughput(Throughput::Elements(1));
        g.bench_function(BenchmarkId::new("encode_predict_decode", d), |b| {
            let (mut z, mut zn, mut xh) = ([0f32; 4], [0f32; 4], [0f32; 4]);
            b.iter(|| {
                model.encode(black_box(&x), &mut z[..d]).unwrap();
                model.predict(&z[..d], black_box(&[1.5]), &mut zn[..d]).unwrap();
                model.decode(&zn[..d], &mut xh).unwrap();
                xh
            })
        });
        g.throughput(Throughput::Elements(50));
        g.bench_function(BenchmarkId::new("rollout_50", d), |b| {
            let us = [0.7f32; 50];
            let mut out = [0f32; 200];
            b.iter(|| {
                model.predict_n(black_box(&[0.3, 0.6, 0.5, 0.4][..d]), &us, &mut out[..50 * d]).unwrap();
                out[0]
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("mpc");
    g.throughput(Throughput::Elements(1));
    for d in [2usize, 4] {
        for n in [10usize, 20, 50] {
            let MpcProblem { a, b, q_z, u_max, states } = mpc_problem(d);
            let cfg = MpcConfig { horizon: n, r: 1e-3, u_max, ..Default::default() };
            // Each form's interior-point solve on every step; the earlier fast path (the
            // unconstrained optimum only) before the sparse QP; the default (with the dual
            // active-set method).
            let with = |fast_path, active_set_budget, form| {
                Mpc::new(&a, &b, &q_z, d, 1, MpcConfig { fast_path, active_set_budget, form, ..cfg.clone() })
            };
            let mut qp = with(false, 0, QpForm::Sparse).unwrap();
            let mut cqp = with(false, 0, QpForm::Condensed).unwrap();
            let mut plain = with(true, 0, QpForm::Sparse).unwrap();
            let mut mpc = with(true, cfg.active_set_budget, QpForm::Sparse).unwrap();
            // Share of the benchmark's states whose first input sits on the bound, the fast
            // path's share, and the agreement of the default and the condensed QP with the
            // sparse QP (where both solved).
            let (mut worst, mut worst_c, mut condensed_failed, mut sparse_failed) = (0.0f64, 0.0f64, 0, 0);
            let active = states
                .iter()
                .filter(|z| {
                    let s = qp.step(z, &[0.0]).unwrap();
                    let v = s.u[0];
                    plain.step(z, &[0.0]).unwrap();
                    let u = mpc.step(z, &[0.0]).unwrap().u[0];
                    if s.status.is_ok() {
                        worst = worst.max((u - v).abs());
                    } else {
                        sparse_failed += 1;
                    }
                    let c = cqp.step(z, &[0.0]).unwrap();
                    if c.status.is_ok() && s.status.is_ok() {
                        worst_c = worst_c.max((c.u[0] - v).abs());
                    } else {
                        condensed_failed += 1;
                    }
                    v.abs() >= u_max - 1e-6
                })
                .count();
            eprintln!(
                "mpc d={d} N={n}: |u| bound active in {active} of {} steps; fast path served {} (unconstrained only: {}; with some inputs on the bound: {}); max |Δu| vs sparse QP: default {worst:.1e}, condensed QP {worst_c:.1e} (solves failed: sparse {sparse_failed}, condensed {condensed_failed})",
                states.len(),
                mpc.fast_steps(),
                plain.fast_steps(),
                mpc.active_set_steps(),
            );
            for (name, m) in [
                ("step_qp", &mut qp),
                ("step_condensed_qp", &mut cqp),
                ("step_unconstrained_fast", &mut plain),
                ("step", &mut mpc),
            ] {
                let mut k = 0;
                g.bench_function(BenchmarkId::new(format!("{name}_d{d}"), n), |bch| {
                    bch.iter(|| {
                        k = (k + 1) % states.len();
                        m.step(black_box(&states[k]), &[0.0]).unwrap().u[0]
                    })
                });
            }
        }
    }
    g.finish();
}

/// The reference cart-pole's linearisation as a latent model: d = 4 is the full state, d = 2 the
/// pole's own (θ, ω) block, which does not depend on the cart in the linearisation. The states
/// are the first 8 closed-loop steps of 25 episodes from tripled initial angles: the transient,
/// where the |u| bound binds, which is the hard case for the solver.
struct MpcProblem {
    a: Vec<f64>,
    b: Vec<f64>,
    q_z: Vec<f64>,
    u_max: f64,
    states: Vec<Vec<f64>>,
}

fn mpc_problem(d: usize) -> MpcProblem {
    let s = Scenario::paper(1).unwrap();
    let rf = s.rule_follower().unwrap();
    let (a4, b4) = rf.plant.linearize_upright();
    let idx: Vec<usize> = if d == 4 { vec![0, 1, 2, 3] } else { vec![2, 3] };
    let a: Vec<f64> = idx.iter().flat_map(|&i| idx.iter().map(move |&j| a4[(i, j)])).collect();
    let b: Vec<f64> = idx.iter().map(|&i| b4[i]).collect();
    let q_x = [1.0, 0.1, 10.0, 0.1];
    let q_z: Vec<f64> =
        idx.iter().flat_map(|&i| idx.iter().map(move |&j| if i == j { q_x[i] } else { 0.0 })).collect();
    let u_max = 10.0;
    // The earlier benchmark state set: the unconstrained fast path before the sparse QP.
    let cfg =
        MpcConfig { horizon: 20, u_max, active_set_budget: 0, form: QpForm::Sparse, ..Default::default() };
    let mut mpc = Mpc::new(&a, &b, &q_z, d, 1, cfg).unwrap();
    let mut states = Vec::new();
    for e in 0..25 {
        let mut rng = stream_rng(3, e);
        let mut x = s.initial.sample(&mut rng);
        x[2] *= 3.0;
        for _ in 0..8 {
            let z: Vec<f64> = idx.iter().map(|&i| x[i]).collect();
            let u = mpc.step(&z, &[0.0]).unwrap().u[0];
            states.push(z);
            x = rf.plant.step_noisy(&x, u, &mut rng);
        }
    }
    MpcProblem { a, b, q_z, u_max, states }
}
