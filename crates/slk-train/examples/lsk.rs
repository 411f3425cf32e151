//! Phase 2 on the paper's systems 2–5 beside both baselines, on a perfect link: the reference
//! DSK model (system 1, 100 trajectories) adapted per system with LSK on 10 % of the data (the
//! first 7 training and 2 validation trajectories), the individual DSK model trained on 100 % of
//! the system's data (baseline 1), the shared model on the pooled data of systems 1–5
//! (baseline 2), and the persistence and DMDc floors. Every method is scored on the same 15 test
//! trajectories of each system (one-step NRMSE, %).
//!
//! `cargo run --release -p slk-train --example lsk [-- --seed 0 --d 2 --preset paper
//! --logic 0 --reference-norm --no-refit --polish N --out DIR]`
//!
//! `--preset paper` (or `plateau`) trains with that preset (default the converged one); `--logic W`
//! sets the phase-2 logic weight (default 0.1; the PyTorch side-by-side uses 0, as its script
//! has no logic loss), and the individual baseline carries the same weight; `--reference-norm`
//! keeps the reference's normalisation in phase 2 (default: refitted per system);
//! `--no-refit` leaves the Koopman refit out of every fit, `--polish N` sets the epochs of
//! the polish after it (the PyTorch script has none: `--polish 0` beside it); `--out DIR`
//! writes each system's data set as `DIR/sys<k>_seed<seed>.json`, which
//! `scripts/pytorch_check/pipeline.py` trains on.

use slk_loop::NrmseTable;
use slk_model::train::{
    DskConfig, LskConfig, Normalisation, train_dsk, train_individual, train_lsk, train_shared,
};
use slk_sim::{Dataset, DatasetConfig, Scenario};
use slk_train::config::{Config, Preset};

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let (mut seed, mut d, mut preset, mut logic) = (0u64, 2usize, Preset::Converged, 0.1f64);
    let mut normalisation = Normalisation::PerSystem;
    let mut out = None::<std::path::PathBuf>;
    let mut refit = true;
    let mut polish = None::<usize>;
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--seed" => seed = value()?.parse()?,
            "--d" => d = value()?.parse()?,
            "--preset" => {
                preset = match value()?.as_str() {
                    "paper" => Preset::Paper,
                    "converged" => Preset::Converged,
                    "plateau" => Preset::Plateau,
                    other => return Err(format!("unknown preset `{other}`").into()),
                }
            }
            "--logic" => logic = value()?.parse()?,
            "--reference-norm" => normalisation = Normalisation::Reference,
            "--no-refit" => refit = false,
            "--polish" => polish = Some(value()?.parse()?),
            "--out" => out = Some(value()?.into()),
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    let mut base = Config::preset(preset);
    if let Some(n) = polish {
        (base.dsk.polish_epochs, base.lsk.polish_epochs) = (n, n);
    }
    let dsk_cfg =
        DskConfig { latent_dim: d, seed, koopman_refit: refit && base.dsk.koopman_refit, ..base.dsk };
    let lsk_cfg = LskConfig {
        seed,
        normalisation,
        logic_weight: logic,
        koopman_refit: refit && base.lsk.koopman_refit,
        ..base.lsk
    };
    let data: Vec<Dataset> = (1..=5u8)
        .map(|id| Dataset::generate(&Scenario::paper(id)?, &DatasetConfig::default(), seed))
        .collect::<Result<_, _>>()?;
    if let Some(dir) = &out {
        std::fs::create_dir_all(dir)?;
        for (k, set) in data.iter().enumerate() {
            set.save(&dir.join(format!("sys{}_seed{seed}.json", k + 1)))?;
        }
    }
    let dsk = train_dsk(&dsk_cfg, &data[0])?;
    let shared = train_shared(&dsk_cfg, &data)?;
    println!(
        "d = {d}, seed {seed}, preset {}, logic weight {logic}, normalisation {normalisation:?}, \
         Koopman refit {}, polish {}; one-step NRMSE (%) on each system's 15 test trajectories\n",
        preset.name(),
        dsk_cfg.koopman_refit,
        dsk_cfg.polish_epochs
    );
    println!(
        "| system | persistence | DMDc (100 %) | reference, unadapted | proposed (LSK, 10 %) | individual (100 %) | shared |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (k, full) in data.iter().enumerate() {
        let mut table = NrmseTable::floors(&full.train, &full.test, &[1])?;
        table.add_model("reference", &dsk.model, &full.test);
        if k == 0 {
            table.add_model("proposed", &dsk.model, &full.test);
        } else {
            let small = Dataset {
                train: full.train[..7].to_vec(),
                validation: full.validation[..2].to_vec(),
                ..full.clone()
            };
            table.add_model("proposed", &train_lsk(&dsk, &small, &lsk_cfg)?.model, &full.test);
        }
        let individual = if logic > 0.0 {
            train_individual(&dsk_cfg, &lsk_cfg, full)?.0
        } else {
            train_dsk(&dsk_cfg, full)?
        };
        table.add_model("individual", &individual.model, &full.test);
        table.add_model("shared", &shared.model, &full.test);
        let v: Vec<String> = table.rows.iter().map(|r| format!("{:.3}", r.values[0])).collect();
        println!("| {} | {} |", k + 1, v.join(" | "));
    }
    Ok(())
}
