//! Phase 1 on one plant (default the reference, system 1): train the DSK model for d = 2 and d = 4 and print
//! the NRMSE table of docs/protocol.md beside the persistence and DMDc floors.
//!
//! `cargo run --release -p slk-train --example dsk [-- --system 1 --seed 0 --trajectories 100 --out DIR]`
//! (`--out` writes the models and the data set, `DIR/data_seed<seed>.json` (system 1) or
//! `DIR/data_sys<system>_seed<seed>.json`, which
//! `scripts/pytorch_check/dsk.py` trains on for the side-by-side with PyTorch)
//! (`--epochs`, `--patience`, `--horizon`, `--lr`, `--goal` (the L5 weight), `--refit true|false`,
//! `--batch`, `--min-delta`, `--schedule factor,patience,min_lr` override the defaults for experiments)

use slk_loop::NrmseTable;
use slk_model::train::{DskConfig, train_dsk};
use slk_sim::{Dataset, DatasetConfig, Scenario};

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let (mut seed, mut trajectories, mut out) = (0u64, 100usize, None::<std::path::PathBuf>);
    let mut system = 1u8;
    let mut base = DskConfig::default();
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--system" => system = value()?.parse()?,
            "--seed" => seed = value()?.parse()?,
            "--trajectories" => trajectories = value()?.parse()?,
            "--out" => out = Some(value()?.into()),
            "--epochs" => base.max_epochs = value()?.parse()?,
            "--horizon" => base.horizon = value()?.parse()?,
            "--lr" => base.adam.lr = value()?.parse()?,
            "--goal" => base.weights.goal = value()?.parse()?,
            "--patience" => base.patience = value()?.parse()?,
            "--refit" => base.koopman_refit = value()?.parse()?,
            "--batch" => base.batch_size = value()?.parse()?,
            "--min-delta" => base.min_delta = value()?.parse()?,
            "--schedule" => {
                // factor,patience,min_lr
                let v: Vec<f64> = value()?.split(',').map(str::parse).collect::<Result<_, _>>()?;
                let [factor, patience, min_lr] = v[..] else {
                    return Err("--schedule factor,patience,min_lr".into());
                };
                base.schedule =
                    slk_autodiff::optim::Schedule::Plateau { factor, patience: patience as usize, min_lr };
            }
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    let scenario = Scenario::paper(system)?;
    let tag = if system == 1 { String::new() } else { format!("sys{system}_") };
    let data = Dataset::generate(&scenario, &DatasetConfig { trajectories, ..Default::default() }, seed)?;
    if let Some(dir) = &out {
        std::fs::create_dir_all(dir)?;
        data.save(&dir.join(format!("data_{tag}seed{seed}.json")))?;
    }
    let depths = [1, 10, 50];
    let mut table = NrmseTable::floors(&data.train, &data.test, &depths)?;
    for d in [2usize, 4] {
        let cfg = DskConfig { latent_dim: d, seed, ..base };
        let t0 = std::time::Instant::now();
        let outcome = train_dsk(&cfg, &data)?;
        eprintln!(
            "d = {d}: {} epochs, best {} (val loss {:.3e}), {:.1} s",
            outcome.history.len(),
            outcome.best_epoch,
            outcome.history[outcome.best_epoch].val_loss,
            t0.elapsed().as_secs_f64()
        );
        table.add_model(&format!("DSK d = {d}"), &outcome.model, &data.test);
        if let Some(dir) = &out {
            std::fs::create_dir_all(dir)?;
            outcome.model.save(&dir.join(format!("dsk_{tag}d{d}_seed{seed}.slk")))?;
        }
    }
    println!(
        "System {system}, {trajectories} trajectories (70/15/15), seed {seed}; NRMSE on the test split:\n"
    );
    print!("{}", table.markdown());
    Ok(())
}
