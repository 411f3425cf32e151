//! slk-core through its public API: allocation-free inference, files, MPC on the cart-pole.

use slk_core::mpc::{Mpc, MpcConfig, MpcStatus};
use slk_core::testing::random_model;
use slk_core::{Dims, Model, Predictor};
use slk_sim::{Scenario, stream_rng};

use crate::alloc_count::allocations;

#[test]
fn encode_predict_decode_allocate_nothing_after_set_up() {
    for d in [2, 4] {
        let model = random_model(Dims { p: 4, q: 1, d, h1: 32 }, d == 4, 42);
        let bytes = model.to_bytes();
        let model = Model::from_bytes(&bytes).unwrap();
        let mut pred = Predictor::new(&model);
        let (mut z, mut zn, mut x, mut jac, mut roll) =
            ([0f32; 4], [0f32; 4], [0f32; 4], [0f32; 16], [0f32; 200]);
        let us = [0.5f32; 50];
        let before = allocations();
        for k in 0..1000 {
            let s = [0.01 * k as f32, 0.0, 0.02, -0.1];
            model.encode(&s, &mut z[..d]).unwrap();
            model.predict(&z[..d], &[1.0], &mut zn[..d]).unwrap();
            model.decode(&zn[..d], &mut x).unwrap();
            model.decoder_jacobian(&z[..d], &mut jac[..4 * d]).unwrap();
            model.predict_n(&z[..d], &us, &mut roll[..50 * d]).unwrap();
            if k % 3 == 0 {
                pred.observe(&z[..d]).unwrap();
            } else {
                pred.propagate(&model, &[1.0]).unwrap();
            }
            // Errors are values, not allocations either.
            assert!(model.encode(&s[..3], &mut z[..d]).is_err());
        }
        assert_eq!(allocations() - before, 0, "d = {d}: the step path allocated");
        assert!(x.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn written_and_reloaded_models_predict_bit_for_bit() {
    let dir = std::env::temp_dir().join(format!("slk-e2e-core-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = random_model(Dims { p: 4, q: 1, d: 4, h1: 32 }, true, 8);
    let path = dir.join("m.slk");
    m.save(&path).unwrap();
    let back = Model::load(&path).unwrap();
    let (mut a, mut b) = ([0f32; 200], [0f32; 200]);
    let us: Vec<f32> = (0..50).map(|t| (t as f32 * 0.3).sin() * 5.0).collect();
    m.predict_n(&[0.2, 0.4, 0.6, 0.8], &us, &mut a).unwrap();
    back.predict_n(&[0.2, 0.4, 0.6, 0.8], &us, &mut b).unwrap();
    assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The cart-pole's linearisation at the top as a latent model (A, B row-major) with the paper's
/// state weights diag(1, 0.1, 10, 0.1).
fn linearised_cart_pole(plant: &slk_sim::CartPole) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (a, b) = plant.linearize_upright();
    let a: Vec<f64> = (0..4).flat_map(|i| (0..4).map(move |j| a[(i, j)])).collect();
    let b: Vec<f64> = b.iter().copied().collect();
    let q_x = [1.0, 0.1, 10.0, 0.1];
    let q_z: Vec<f64> = (0..16).map(|k| if k % 5 == 0 { q_x[k / 5] } else { 0.0 }).collect();
    (a, b, q_z)
}

#[test]
fn mpc_on_the_linearised_model_drives_system_1_to_its_target() {
    // Identity encoder/decoder: the latent is the state deviation from the set-point.
    let s = Scenario::paper(1).unwrap();
    let rf = s.rule_follower().unwrap();
    let (a, b, q_z) = linearised_cart_pole(&rf.plant);
    let cfg = MpcConfig { horizon: 20, r: 1e-3, u_max: rf.plant.u_max(), ..Default::default() };
    let mut mpc = Mpc::new(&a, &b, &q_z, 4, 1, cfg).unwrap();
    let xs = s.setpoint();
    let mut total = 0.0;
    let episodes = 5;
    for e in 0..episodes {
        let mut rng = stream_rng(7, e);
        let mut x = s.initial.sample(&mut rng);
        let mut u = 0.0;
        let mut states = vec![x];
        for _ in 0..s.steps {
            let dev: Vec<f64> = (0..4).map(|i| x[i] - xs[i]).collect();
            let step = mpc.step(&dev, &[u]).unwrap();
            assert!(step.status.is_ok(), "{:?}", step.status);
            u = step.u[0];
            assert!(u.abs() <= rf.plant.u_max() + 1e-9);
            x = rf.plant.step_noisy(&x, u, &mut rng);
            states.push(x);
        }
        total += s.score.score(&states, s.system.beta);
        assert!((x[0] - s.system.beta).abs() < 0.05, "episode {e}: final position {}", x[0]);
    }
    let score = total / episodes as f64;
    assert!(score >= 0.95, "MPC score {score}");
    assert_eq!(mpc.failures(), 0);
}

/// Allocations over the fast-path steps of saturated cart-pole episodes (tripled initial
/// angles: most go through the dual active-set method, whose work vectors the controller keeps
/// between steps), each step made by `step`; and the number of steps counted.
fn fast_path_allocations(step: impl Fn(&mut Mpc, &[f64]) -> f64) -> (u64, u64) {
    let s = Scenario::paper(1).unwrap();
    let rf = s.rule_follower().unwrap();
    let (a, b, q_z) = linearised_cart_pole(&rf.plant);
    let cfg = MpcConfig { horizon: 20, r: 1e-3, u_max: 10.0, ..Default::default() };
    let mut mpc = Mpc::new(&a, &b, &q_z, 4, 1, cfg).unwrap();
    let (mut fast, mut active, mut steps, mut allocated) = (0, 0, 0u64, 0u64);
    for e in 0..10 {
        let mut rng = stream_rng(3, e);
        let mut x = s.initial.sample(&mut rng);
        x[2] *= 3.0;
        if e == 1 {
            // The first episode warmed the buffers up; count from here.
            (fast, active) = (mpc.fast_steps(), mpc.active_set_steps());
        }
        for _ in 0..8 {
            let before = allocations();
            let u = step(&mut mpc, &x);
            if e > 0 {
                allocated += allocations() - before;
                steps += 1;
            }
            x = rf.plant.step_noisy(&x, u, &mut rng);
        }
    }
    assert_eq!(mpc.fast_steps() - fast, steps, "every step served by the fast path");
    assert!(
        mpc.active_set_steps() - active > steps / 4,
        "bounds on in {} of {steps}",
        mpc.active_set_steps() - active
    );
    (allocated, steps)
}

#[test]
fn a_fast_path_step_allocates_only_the_input_it_returns() {
    let (allocated, steps) = fast_path_allocations(|mpc, x| mpc.step(x, &[0.0]).unwrap().u[0]);
    assert_eq!(allocated, steps, "one allocation a step: the returned input");
}

#[test]
fn a_fast_path_step_into_the_callers_buffer_allocates_nothing() {
    let (allocated, steps) = fast_path_allocations(|mpc, x| {
        let mut u = [f64::NAN];
        let o = mpc.step_into(x, &[0.0], &mut u).unwrap();
        assert_eq!((o.status, o.iterations), (MpcStatus::Solved, 0));
        u[0]
    });
    assert!(steps > 0);
    assert_eq!(allocated, 0, "no allocation in {steps} steps");
}

#[test]
fn the_dual_active_set_method_solves_the_saturated_cart_pole_steps_as_the_qp_does() {
    // Tripled initial angles: the plan saturates over most or all of the horizon and the
    // multipliers reach 1e11 (an unstable model), the hard case for the fast path.
    let s = Scenario::paper(1).unwrap();
    let rf = s.rule_follower().unwrap();
    let (a, b, q_z) = linearised_cart_pole(&rf.plant);
    for horizon in [20, 50] {
        let cfg = MpcConfig { horizon, r: 1e-3, u_max: 10.0, ..Default::default() };
        let mut fast = Mpc::new(&a, &b, &q_z, 4, 1, cfg.clone()).unwrap();
        let mut qp = Mpc::new(&a, &b, &q_z, 4, 1, MpcConfig { fast_path: false, ..cfg }).unwrap();
        let (mut steps, mut compared, mut saturated) = (0, 0, 0);
        for e in 0..10 {
            let mut rng = stream_rng(3, e);
            let mut x = s.initial.sample(&mut rng);
            x[2] *= 3.0;
            for _ in 0..8 {
                let f = fast.step(&x, &[0.0]).unwrap();
                assert!(f.status.is_ok(), "N = {horizon}: {:?}", f.status);
                let plan = fast.planned_inputs().unwrap();
                assert!(plan.iter().all(|u| u.abs() <= 10.0), "N = {horizon}");
                saturated += usize::from(plan.iter().all(|u| u.abs() == 10.0));
                let q = qp.step(&x, &[0.0]).unwrap();
                // Clarabel itself fails on some of these steps; where it solves, the two agree.
                if q.status.is_ok() {
                    compared += 1;
                    assert!((f.u[0] - q.u[0]).abs() < 1e-4, "N = {horizon}: {} vs {}", f.u[0], q.u[0]);
                }
                steps += 1;
                x = rf.plant.step_noisy(&x, f.u[0], &mut rng);
            }
        }
        assert_eq!(fast.fast_steps(), steps, "N = {horizon}: every step served by the fast path");
        assert!(
            fast.active_set_steps() > steps / 4,
            "N = {horizon}: {} with bounds on",
            fast.active_set_steps()
        );
        assert!(
            saturated > 0 && compared > steps / 2,
            "N = {horizon}: {saturated} saturated, {compared} compared"
        );
    }
}
