//! System 1 in closed loop (docs/control.md): the three controllers with DSK models of d = 2 and 4,
//! the paper's losses (L5 weight 0) and the goal-oriented weight 10, over a perfect link and
//! a 15 dB link, 10 episodes each.
//!
//! `cargo run --release -p slk-train --example control [-- --seed 0]`

use slk_channel::LinkParams;
use slk_loop::{ControlConfig, Controller, Dmdc, run_control};
use slk_model::LossWeights;
use slk_model::train::{DskConfig, train_dsk};
use slk_sim::{Dataset, DatasetConfig, Scenario};

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut seed = 0u64;
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        match flag.as_str() {
            "--seed" => seed = it.next().ok_or("--seed needs a value")?.parse()?,
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    let s = Scenario::paper(1)?;
    let data = Dataset::generate(&s, &DatasetConfig::default(), seed)?;
    let dmdc = Dmdc::fit(&data.train)?;
    let cfg = ControlConfig { episodes: 10, seed, ..Default::default() };
    println!(
        "| model | controller | perfect link | 15 dB | reference | uplink kbit (15 dB) | solver fallbacks |"
    );
    println!("|---|---|---|---|---|---|---|");
    let row = |name: &str, controller: Controller<'_>| -> Result<(), Box<dyn std::error::Error>> {
        let a = run_control(&s, controller, &LinkParams::with_snr_db(150.0), &cfg)?;
        let b = run_control(&s, controller, &LinkParams::with_snr_db(15.0), &cfg)?;
        let kind = controller.kind();
        println!(
            "| {name} | {kind:?} | {:.3} | {:.3} | {:.3} | {:.1} | {} |",
            a.score,
            b.score,
            a.reference_score,
            b.uplink_bits as f64 / 1e3,
            a.solver_failures + b.solver_failures
        );
        Ok(())
    };
    row("DMDc (full state)", Controller::DmdcMpc(&dmdc))?;
    for d in [2usize, 4] {
        for goal in [0.0, 10.0] {
            let weights = LossWeights { goal, ..Default::default() };
            let m = train_dsk(&DskConfig { latent_dim: d, seed, weights, ..Default::default() }, &data)?;
            let (model, plant) = (&m.model, &dmdc);
            for controller in [
                Controller::LatentMpc(model),
                Controller::DecodedMpc { model, plant },
                Controller::DecodedLqr { model, plant },
                Controller::OracleLqr(model),
            ] {
                row(&format!("DSK d = {d}, L5 = {goal}"), controller)?;
            }
        }
    }
    Ok(())
}
