//! fit → adapt → eval for a plant of one's own, through the real binary.

use std::process::Command;

#[test]
fn fit_adapt_eval_on_a_user_defined_plant() {
    let dir = std::env::temp_dir().join(format!("slk-steps-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plant = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/plants/light_long_plant.toml");
    // A small config so the test runs in seconds in the test profile.
    let cfg = dir.join("small.toml");
    std::fs::write(&cfg, "trajectories = 30\nadapt_fraction = 0.3\n[dsk]\nmax_epochs = 20\n[lsk]\nmax_epochs = 20\n[control]\nepisodes = 3\n").unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_slk-train")).args(args).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let (reference, target, json) = (dir.join("ref.slk"), dir.join("target.slk"), dir.join("eval.json"));
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
    run(&["fit", "--system", "1", "--d", "4", "--config", &p(&cfg), "--out", &p(&reference)]);
    run(&["adapt", "--from", &p(&reference), "--system", plant, "--config", &p(&cfg), "--out", &p(&target)]);
    let table =
        run(&["eval", "--model", &p(&target), "--system", plant, "--config", &p(&cfg), "--json", &p(&json)]);
    assert!(table.contains("latent-mpc") && table.contains("persistence"), "{table}");
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(e["system"], 101);
    for c in e["control"].as_array().unwrap() {
        let (score, reference) = (c["score"].as_f64().unwrap(), c["reference_score"].as_f64().unwrap());
        assert!((0.0..=1.0).contains(&score), "{c}");
        assert!(reference >= 0.9, "the true-model LQR holds the new plant: {c}");
    }
    let model = e["prediction"][0]["nrmse"][0].as_f64().unwrap();
    assert!(model.is_finite() && model > 0.0);
    // Both models load in slk-core; the adapted one carries its LSK block.
    let r = slk_core::Model::from_bytes(&std::fs::read(&reference).unwrap()).unwrap();
    let t = slk_core::Model::from_bytes(&std::fs::read(&target).unwrap()).unwrap();
    assert!(!r.has_lsk() && t.has_lsk() && t.dims().d == 4);
    // An adapted model is not a phase-1 model to adapt again.
    let e = slk_model::train::DskOutcome::from_model(&t).unwrap_err().to_string();
    assert!(e.contains("LSK block"), "{e}");
    // A bad plant file is an error naming the field.
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        std::fs::read_to_string(plant).unwrap().replace("pole_mass = 2.0", "pole_mass = -1.0"),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_slk-train"))
        .args(["eval", "--model", &p(&target), "--system", &p(&bad)])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("pole_mass"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_phase_one_model_read_back_is_the_same_model() {
    use slk_model::train::{DskConfig, DskOutcome, train_dsk};
    use slk_sim::{Dataset, DatasetConfig, Scenario};
    let data = Dataset::generate(
        &Scenario::paper(1).unwrap(),
        &DatasetConfig { trajectories: 12, ..Default::default() },
        4,
    )
    .unwrap();
    let dsk = train_dsk(&DskConfig { latent_dim: 3, max_epochs: 3, ..Default::default() }, &data).unwrap();
    let back = DskOutcome::from_model(&dsk.model).unwrap();
    assert_eq!(back.model.to_bytes(), dsk.model.to_bytes());
    assert_eq!(back.store.params.len(), dsk.store.params.len());
}
