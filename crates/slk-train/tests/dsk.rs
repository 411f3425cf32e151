//! Phase 1 end to end on small data: determinism, the saved model, the floors.

use slk_core::Model;
use slk_loop::NrmseTable;
use slk_model::train::{DskConfig, train_dsk};
use slk_sim::{Dataset, DatasetConfig, Scenario};

fn small_data() -> Dataset {
    Dataset::generate(
        &Scenario::paper(1).unwrap(),
        &DatasetConfig { trajectories: 12, ..Default::default() },
        4,
    )
    .unwrap()
}

fn quick(d: usize, seed: u64) -> DskConfig {
    DskConfig { latent_dim: d, max_epochs: 4, seed, ..Default::default() }
}

#[test]
fn training_is_deterministic_for_a_seed() {
    let data = small_data();
    let a = train_dsk(&quick(2, 7), &data).unwrap();
    let b = train_dsk(&quick(2, 7), &data).unwrap();
    let c = train_dsk(&quick(2, 8), &data).unwrap();
    let bits = |m: &Model| m.stored().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.model), bits(&b.model));
    assert_eq!(a.history, b.history);
    assert_ne!(bits(&a.model), bits(&c.model));
}

#[test]
fn training_lowers_the_loss_and_the_saved_model_predicts_as_the_trained_one() {
    let data = small_data();
    let out =
        train_dsk(&DskConfig { latent_dim: 4, max_epochs: 40, patience: 40, ..Default::default() }, &data)
            .unwrap();
    let first = out.history[0].val_loss;
    let best = out.history[out.best_epoch].val_loss;
    assert!(best < 0.5 * first, "validation loss {first} -> {best}");
    let dir = std::env::temp_dir().join(format!("slk-train-dsk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("dsk.slk");
    out.model.save(&path).unwrap();
    let back = Model::load(&path).unwrap();
    let t = &data.test[0];
    for k in 0..20 {
        let x: Vec<f32> = t.states[k].iter().map(|&v| v as f32).collect();
        let (mut z1, mut z2, mut n1, mut n2) = ([0f32; 4], [0f32; 4], [0f32; 4], [0f32; 4]);
        let (mut x1, mut x2) = ([0f32; 4], [0f32; 4]);
        out.model.encode(&x, &mut z1).unwrap();
        back.encode(&x, &mut z2).unwrap();
        out.model.predict(&z1, &[t.inputs[k] as f32], &mut n1).unwrap();
        back.predict(&z2, &[t.inputs[k] as f32], &mut n2).unwrap();
        out.model.decode(&n1, &mut x1).unwrap();
        back.decode(&n2, &mut x2).unwrap();
        assert_eq!(x1.map(f32::to_bits), x2.map(f32::to_bits));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_table_holds_the_floors_and_the_model() {
    let data = small_data();
    let out = train_dsk(&quick(2, 1), &data).unwrap();
    let mut table = NrmseTable::floors(&data.train, &data.test, &[1, 10]).unwrap();
    table.add_model("DSK", &out.model, &data.test);
    assert_eq!(table.rows.len(), 3);
    assert!(
        table.rows.iter().all(|r| r.values.len() == 2 && r.values.iter().all(|v| v.is_finite() && *v >= 0.0))
    );
    // Persistence at one step is the mean step size over the range: well above zero here.
    assert!(table.rows[0].values[0] > 1.0);
    let md = table.markdown();
    assert!(md.contains("persistence") && md.contains("DMDc") && md.contains("DSK"));
}

#[test]
fn bad_configs_and_data_are_errors() {
    let data = small_data();
    let e = train_dsk(&DskConfig { latent_dim: 0, ..Default::default() }, &data).unwrap_err();
    assert!(e.to_string().contains("latent_dim"), "{e}");
    let adam = slk_autodiff::optim::AdamConfig { lr: -1.0, ..Default::default() };
    let e = train_dsk(&DskConfig { adam, ..Default::default() }, &data).unwrap_err();
    assert!(e.to_string().contains("adam.lr"), "{e}");
    let mut no_val = data.clone();
    no_val.validation.clear();
    assert!(train_dsk(&quick(2, 0), &no_val).is_err());
    let e = train_dsk(&DskConfig { horizon: 300, ..Default::default() }, &data).unwrap_err();
    assert!(e.to_string().contains("horizon"), "{e}");
}

/// Mean |K (x − Ψ⁻¹(Ψ(x)))| over the test states, in newtons: the force error an LQR acting on
/// the decoded state makes.
fn control_error(model: &Model, data: &Dataset) -> f64 {
    let k = data.scenario.rule_follower().unwrap().lqr.gain();
    let (mut z, mut xh) = ([0f32; 2], [0f32; 4]);
    let mut sum = 0.0;
    let mut n = 0;
    for t in &data.test {
        for x in &t.states {
            model.encode(&x.map(|v| v as f32), &mut z).unwrap();
            model.decode(&z, &mut xh).unwrap();
            sum += (0..4).map(|i| k[i] * (x[i] - f64::from(xh[i]))).sum::<f64>().abs();
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn the_goal_oriented_loss_cuts_the_controllers_reconstruction_error() {
    let data = Dataset::generate(
        &Scenario::paper(1).unwrap(),
        &DatasetConfig { trajectories: 20, ..Default::default() },
        2,
    )
    .unwrap();
    let base = DskConfig { latent_dim: 2, max_epochs: 15, patience: 15, ..Default::default() };
    let plain = train_dsk(&base, &data).unwrap();
    let goal = DskConfig { weights: slk_model::LossWeights { goal: 10.0, ..Default::default() }, ..base };
    let goal = train_dsk(&goal, &data).unwrap();
    let (e0, e10) = (control_error(&plain.model, &data), control_error(&goal.model, &data));
    eprintln!("mean |K (x - x_hat)|: weight 0 -> {e0:.4} N, weight 10 -> {e10:.4} N");
    assert!(e10 < 0.7 * e0, "L5 should cut the control error: {e0} -> {e10}");
}

#[test]
fn the_shared_baseline_pools_systems() {
    let a = small_data();
    let b = Dataset::generate(
        &Scenario::paper(3).unwrap(),
        &DatasetConfig { trajectories: 12, ..Default::default() },
        5,
    )
    .unwrap();
    let out = slk_model::train::train_shared(&quick(2, 0), &[a.clone(), b.clone()]).unwrap();
    // The pooled normalisation sees both systems: the position spread covers β = 3.
    assert!(out.norm.x_mean[0] > 0.5, "pooled mean position {}", out.norm.x_mean[0]);
    assert!(slk_model::train::train_shared(&quick(2, 0), &[]).is_err());
}

#[test]
fn the_shared_baseline_with_l5_weighs_each_sample_with_its_own_systems_gain() {
    // Systems 2 and 4: different poles, so different LQR gains.
    let data = |id: u8| {
        Dataset::generate(
            &Scenario::paper(id).unwrap(),
            &DatasetConfig { trajectories: 20, ..Default::default() },
            3,
        )
        .unwrap()
    };
    let (a, b) = (data(2), data(4));
    let k = |d: &Dataset| d.scenario.rule_follower().unwrap().lqr.gain();
    assert!((0..4).any(|i| (k(&a)[i] - k(&b)[i]).abs() > 0.1 * k(&a)[i].abs()), "the gains differ");
    let base = DskConfig { latent_dim: 2, max_epochs: 15, patience: 15, ..Default::default() };
    let goal = DskConfig { weights: slk_model::LossWeights { goal: 10.0, ..Default::default() }, ..base };
    let pooled = [a.clone(), b.clone()];
    let plain = slk_model::train::train_shared(&base, &pooled).unwrap();
    let with_goal = slk_model::train::train_shared(&goal, &pooled).unwrap();
    // Each system's own control error falls: its samples were weighed with its gain.
    for d in [&a, &b] {
        let (e0, e10) = (control_error(&plain.model, d), control_error(&with_goal.model, d));
        eprintln!("system {}: mean |K (x - x_hat)| {e0:.4} -> {e10:.4} N", d.scenario.system.id);
        assert!(e10 < 0.8 * e0, "system {}: {e0} -> {e10}", d.scenario.system.id);
    }
    // Deterministic.
    let again = slk_model::train::train_shared(&goal, &pooled).unwrap();
    assert_eq!(again.model.to_bytes(), with_goal.model.to_bytes());
}

#[test]
fn the_individual_baseline_adds_the_logic_loss_and_without_it_is_phase_one() {
    let data = Dataset::generate(
        &Scenario::paper(2).unwrap(),
        &DatasetConfig { trajectories: 12, ..Default::default() },
        6,
    )
    .unwrap();
    let cfg = quick(2, 3);
    let plain = train_dsk(&cfg, &data).unwrap();
    let logic = slk_model::train::LskConfig { mine_after: 1, ..Default::default() };
    let (with, rule) = slk_model::train::train_individual(&cfg, &logic, &data).unwrap();
    let rule = rule.expect("mined after one epoch");
    assert!(rule.text.starts_with("always[151,251]"));
    let bits = |m: &Model| m.stored().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_ne!(bits(&with.model), bits(&plain.model), "L4 must change the training");
    // With L4's weight at 0 the baseline is exactly phase 1.
    let off = slk_model::train::LskConfig { logic_weight: 0.0, ..logic };
    let (same, none) = slk_model::train::train_individual(&cfg, &off, &data).unwrap();
    assert!(none.is_none());
    assert_eq!(bits(&same.model), bits(&plain.model));
}

#[test]
fn the_polish_after_the_refit_keeps_the_refitted_pair_and_trains_the_networks() {
    use slk_core::Section;
    let data = small_data();
    let cfg =
        |polish_epochs| DskConfig { latent_dim: 2, max_epochs: 15, polish_epochs, ..Default::default() };
    let (plain, polished) = (train_dsk(&cfg(0), &data).unwrap(), train_dsk(&cfg(6), &data).unwrap());
    let bits = |m: &Model, s: Section| m.section(s).iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    // The latent pair is the refit's in both: the polish holds it.
    for s in [Section::DA, Section::DB] {
        assert_eq!(bits(&plain.model, s), bits(&polished.model, s));
    }
    // The polish's epochs follow the fit's in the history, numbered on.
    assert_eq!(polished.history.len(), plain.history.len() + 6);
    assert_eq!(polished.history[plain.history.len()].epoch, plain.history.len());
    // Kept only if it lowered the validation loss: then the networks moved, else they did not.
    let polish_best =
        polished.history[plain.history.len()..].iter().map(|h| h.val_loss).fold(f64::INFINITY, f64::min);
    let moved = bits(&plain.model, Section::DecW2) != bits(&polished.model, Section::DecW2);
    assert!(polish_best.is_finite());
    assert!(moved, "on this data the polish lowers the validation loss and is kept");
}
