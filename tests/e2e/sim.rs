//! slk-sim through its public API: physics, integration order, LQR, scores, data.

use slk_sim::physics::dynamics::{energy, momentum};
use slk_sim::{
    CartPole, CartPoleParams, Dataset, DatasetConfig, Scenario, SimConfig, State, System, stream_rng,
};

fn unforced_run(params: CartPoleParams, h: f64, seconds: f64, x0: State) -> Vec<State> {
    let cfg = SimConfig { tau: h, substeps: 1, process_noise_std: 0.0, ..SimConfig::default() };
    let plant = CartPole::new(params, cfg).unwrap();
    let n = (seconds / h).round() as usize;
    let mut xs = Vec::with_capacity(n + 1);
    let mut x = x0;
    xs.push(x);
    for _ in 0..n {
        x = plant.step(&x, 0.0);
        xs.push(x);
    }
    xs
}

#[test]
fn energy_and_momentum_are_conserved_over_100_s() {
    // The pole starts tilted and swings through the bottom repeatedly: a hard, non-linear test.
    let x0 = [0.0, 0.5, 0.8, 0.3];
    for sys in System::paper_all() {
        let pp = sys.params;
        let xs = unforced_run(pp, 5e-4, 100.0, x0);
        let (e0, m0) = (energy(&pp, &x0), momentum(&pp, &x0));
        let mut worst = (0.0f64, 0.0f64);
        for x in &xs {
            worst.0 = worst.0.max(((energy(&pp, x) - e0) / e0).abs());
            worst.1 = worst.1.max(((momentum(&pp, x) - m0) / m0).abs());
        }
        assert!(worst.0 < 1e-6, "system {}: energy drift {:e}", sys.id, worst.0);
        assert!(worst.1 < 1e-6, "system {}: momentum drift {:e}", sys.id, worst.1);
        // The motion really is large: the pole goes far from upright.
        assert!(xs.iter().any(|x| x[2].cos() < 0.0), "system {} never swung down", sys.id);
    }
}

#[test]
fn rk4_is_fourth_order_on_the_cart_pole() {
    // Horizons of a few fall times: over long swings the global error changes sign along the
    // orbit, so a ratio read at one instant stops measuring the order.
    for (id, t) in [(1, 0.4), (5, 1.0)] {
        let pp = System::paper(id).unwrap().params;
        let x0 = [0.0, 0.2, 0.3, -0.2];
        let reference = *unforced_run(pp, 1e-4, t, x0).last().unwrap();
        let err = |h: f64| {
            let x = *unforced_run(pp, h, t, x0).last().unwrap();
            x.iter().zip(&reference).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt()
        };
        for h in [0.02, 0.01, 0.005] {
            let ratio = err(h) / err(h / 2.0);
            assert!((12.0..=20.0).contains(&ratio), "system {id}, h = {h}: error ratio {ratio}");
        }
    }
}

#[test]
fn lqr_stabilises_all_five_and_scores_on_a_perfect_link() {
    for id in 1..=5 {
        let s = Scenario::paper(id).unwrap();
        let rf = s.rule_follower().unwrap();
        let rho = rf.lqr.closed_loop_spectral_radius();
        assert!(rho < 1.0, "system {id}: spectral radius {rho}");
        let mut total = 0.0;
        let episodes = 20;
        for e in 0..episodes {
            let mut rng = stream_rng(100 + u64::from(id), e);
            let x0 = s.initial.sample(&mut rng);
            let tr = rf.episode(x0, false, &mut rng).unwrap();
            total += s.score.score(&tr.states, s.system.beta);
        }
        let score = total / episodes as f64;
        assert!(score >= 0.95, "system {id}: reference score {score}");
    }
}

#[test]
fn datasets_are_bit_identical_for_a_seed_and_differ_across_seeds() {
    let s = Scenario::paper(4).unwrap();
    let cfg = DatasetConfig { trajectories: 20, ..Default::default() };
    let a = Dataset::generate(&s, &cfg, 5).unwrap();
    let b = Dataset::generate(&s, &cfg, 5).unwrap();
    let c = Dataset::generate(&s, &cfg, 6).unwrap();
    let bits = |d: &Dataset| -> Vec<u64> {
        d.all()
            .flat_map(|t| t.states.iter().flatten().chain(&t.inputs).map(|v| v.to_bits()).collect::<Vec<_>>())
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    assert_eq!((a.train.len(), a.validation.len(), a.test.len()), (14, 3, 3));
    // Exploration makes the inputs differ from the pure LQR law.
    let rf = s.rule_follower().unwrap();
    let t = &a.train[0];
    let dev = t.states.iter().zip(&t.inputs).map(|(x, u)| (u - rf.plant.saturate(rf.lqr.control(x))).abs());
    assert!(dev.fold(0.0, f64::max) > 0.1 * rf.exploration_std);
}

#[test]
fn dataset_file_round_trip_and_bad_file() {
    let dir = std::env::temp_dir().join(format!("slk-e2e-data-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = Scenario::paper(2).unwrap();
    let d = Dataset::generate(&s, &DatasetConfig { trajectories: 5, ..Default::default() }, 1).unwrap();
    let path = dir.join("d.json");
    d.save(&path).unwrap();
    assert_eq!(Dataset::load(&path).unwrap(), d);
    std::fs::write(&path, b"{\"scenario\": 3}").unwrap();
    assert!(matches!(Dataset::load(&path), Err(slk_sim::Error::Json(_))));
    assert!(matches!(Dataset::load(&dir.join("none.json")), Err(slk_sim::Error::Io { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn invalid_parameters_are_errors_not_panics() {
    for (m, mc, l) in [(0.0, 1.0, 1.0), (1.0, -1.0, 1.0), (1.0, 1.0, f64::NAN), (f64::INFINITY, 1.0, 1.0)] {
        assert!(CartPoleParams::new(m, mc, l).is_err());
    }
    let mut s = Scenario::paper(1).unwrap();
    s.sim.tau = -0.1;
    assert!(s.rule_follower().is_err());
    assert!(Scenario::paper(9).is_err());
}
