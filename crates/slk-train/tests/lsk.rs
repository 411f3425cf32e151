//! Phase 2 end to end on small data: frozen DSK, moving adapters, a mined rule, a valid model.

use slk_core::{Model, Section};
use slk_loop::NrmseTable;
use slk_model::train::{DskConfig, LogicGradient, LskConfig, train_dsk, train_lsk};
use slk_sim::{Dataset, DatasetConfig, Scenario};

fn data(system: u8, n: usize, seed: u64) -> Dataset {
    Dataset::generate(
        &Scenario::paper(system).unwrap(),
        &DatasetConfig { trajectories: n, ..Default::default() },
        seed,
    )
    .unwrap()
}

#[test]
fn phase_two_adapts_with_dsk_frozen_and_a_mined_rule() {
    let reference = data(1, 20, 3);
    let dsk =
        train_dsk(&DskConfig { latent_dim: 2, max_epochs: 6, ..Default::default() }, &reference).unwrap();
    let target = data(2, 10, 4);
    for logic_gradient in [LogicGradient::Exact, LogicGradient::Smooth { temperature: 50.0 }] {
        let cfg = LskConfig { max_epochs: 6, mine_after: 2, logic_gradient, ..Default::default() };
        let out = train_lsk(&dsk, &target, &cfg).unwrap();
        assert!(out.model.has_lsk());
        // D_A and D_B are frozen: the same bits as the reference model's.
        assert_eq!(out.model.section(Section::DA), dsk.model.section(Section::DA));
        assert_eq!(out.model.section(Section::DB), dsk.model.section(Section::DB));
        // The adapters started at the identity and moved.
        let la = out.model.section(Section::LA);
        assert!(
            la.iter().enumerate().any(|(i, v)| (v - if i % 3 == 0 { 1.0 } else { 0.0 }).abs() > 1e-6),
            "{la:?}"
        );
        let rule = out.rule.as_ref().expect("mined after 2 epochs");
        assert!(rule.epsilon >= 0.0 && rule.beta > 0.0 && rule.beta < 1.0, "{rule:?}");
        assert!(rule.text.starts_with("always[151,251]"));
        assert!(out.history.iter().all(|h| h.train_loss.is_finite() && h.val_loss.is_finite()));
        let rho = slk_model::train::rule_robustness(&out.model, rule, &target.test[0]).unwrap();
        assert!(rho.is_finite());
        // The file round trip keeps the LSK block.
        let back = Model::from_bytes(&out.model.to_bytes()).unwrap();
        assert_eq!(back, out.model);
        // The table takes the adapted model like any other.
        let mut table = NrmseTable::floors(&target.train, &target.test, &[1]).unwrap();
        table.add_model("LSK", &out.model, &target.test);
        assert!(table.rows[2].values[0].is_finite());
    }
}

#[test]
fn bad_phase_two_configs_are_errors() {
    let reference = data(1, 12, 3);
    let dsk = train_dsk(&DskConfig { max_epochs: 1, ..Default::default() }, &reference).unwrap();
    let target = data(2, 10, 4);
    let e = train_lsk(&dsk, &target, &LskConfig { quantile: 1.5, ..Default::default() }).unwrap_err();
    assert!(e.to_string().contains("quantile"), "{e}");
    let e = train_lsk(
        &dsk,
        &target,
        &LskConfig { logic_gradient: LogicGradient::Smooth { temperature: 0.0 }, ..Default::default() },
    )
    .unwrap_err();
    assert!(e.to_string().contains("temperature"), "{e}");
}

#[test]
fn per_system_normalisation_is_refitted_and_stored() {
    let reference = data(1, 12, 3);
    let dsk = train_dsk(&DskConfig { max_epochs: 2, ..Default::default() }, &reference).unwrap();
    let target = data(4, 10, 4);
    let cfg = LskConfig {
        max_epochs: 3,
        mine_after: 1,
        normalisation: slk_model::train::Normalisation::PerSystem,
        ..Default::default()
    };
    let out = train_lsk(&dsk, &target, &cfg).unwrap();
    let refit = slk_model::Normaliser::fit(&target.train, cfg.state_scale).unwrap();
    assert_eq!(
        out.model.section(Section::XMean),
        refit.x_mean.iter().map(|&v| v as f32).collect::<Vec<_>>().as_slice()
    );
    assert_eq!(
        out.model.section(Section::XStd),
        refit.x_std.iter().map(|&v| v as f32).collect::<Vec<_>>().as_slice()
    );
    assert_ne!(out.model.section(Section::XMean), dsk.model.section(Section::XMean));
    let kept = train_lsk(
        &dsk,
        &target,
        &LskConfig { normalisation: slk_model::train::Normalisation::Reference, ..cfg },
    )
    .unwrap();
    assert_eq!(kept.model.section(Section::XMean), dsk.model.section(Section::XMean));
}
