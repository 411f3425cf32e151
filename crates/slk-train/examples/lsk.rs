//! Phase 2 on the paper's systems 2–5: the reference DSK model (system 1, 100 trajectories)
//! adapted per system with LSK on 10 % of the data (7 training + 2 validation trajectories),
//! beside the unadapted reference model, an individual DSK model trained on 100 % of the
//! system's data (baseline 1 without its logic loss), and the persistence and DMDc floors.
//! Every method is scored on the same 15 test trajectories of each system.
//!
//! `cargo run --release -p slk-train --example lsk [-- --seed 0 --d 2 --per-system]`
//! (`--per-system` refits the normalisation on each system's 10 %; default: the reference's)

use slk_sim::{Dataset, DatasetConfig, Scenario};
use slk_train::eval::NrmseTable;
use slk_train::train::{DskConfig, LskConfig, train_dsk, train_lsk};

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let (mut seed, mut d) = (0u64, 2usize);
    let mut normalisation = slk_train::train::Normalisation::Reference;
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--seed" => seed = value()?.parse()?,
            "--d" => d = value()?.parse()?,
            "--per-system" => normalisation = slk_train::train::Normalisation::PerSystem,
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    let reference = Dataset::generate(&Scenario::paper(1)?, &DatasetConfig::default(), seed)?;
    let dsk = train_dsk(&DskConfig { latent_dim: d, seed, ..Default::default() }, &reference)?;
    println!(
        "d = {d}, seed {seed}, normalisation {normalisation:?}; one-step NRMSE on each system's 15 test trajectories\n"
    );
    println!(
        "| system | persistence | DMDc (100 %) | reference DSK, unadapted | LSK (10 %) | individual DSK (100 %) | LSK rule ρ̃ on test (mean) |"
    );
    println!("|---|---|---|---|---|---|---|");
    for id in 2..=5u8 {
        let full = Dataset::generate(&Scenario::paper(id)?, &DatasetConfig::default(), seed)?;
        let small = Dataset {
            train: full.train[..7].to_vec(),
            validation: full.validation[..2].to_vec(),
            test: full.test.clone(),
            ..full.clone()
        };
        let mut table = NrmseTable::floors(&full.train, &full.test, &[1])?;
        table.add_model("reference", &dsk.model, &full.test);
        let lsk = train_lsk(&dsk, &small, &LskConfig { seed, normalisation, ..Default::default() })?;
        table.add_model("LSK", &lsk.model, &full.test);
        let individual = train_dsk(&DskConfig { latent_dim: d, seed, ..Default::default() }, &full)?;
        table.add_model("individual", &individual.model, &full.test);
        let rho = match &lsk.rule {
            Some(rule) => {
                let r: Result<Vec<f64>, _> = full
                    .test
                    .iter()
                    .map(|t| slk_train::train::rule_robustness(&lsk.model, rule, t))
                    .collect();
                let r = r?;
                format!("{:.4} ({})", r.iter().sum::<f64>() / r.len() as f64, rule.text)
            }
            None => "no rule".into(),
        };
        let v: Vec<String> = table.rows.iter().map(|r| format!("{:.3} %", r.values[0])).collect();
        println!("| {id} | {} | {} | {} | {} | {} | {rho} |", v[0], v[1], v[2], v[3], v[4]);
    }
    Ok(())
}
