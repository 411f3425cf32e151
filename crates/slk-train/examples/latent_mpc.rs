//! Latent MPC variants on trained models, without retraining:
//! `cargo run --release -p slk-train --example latent_mpc -- RUN/models/UNIT [METHOD]` runs the
//! latent MPC of each system's model (default method `proposed`) at 15 dB over 10 episodes with
//! each variant of the cost, target and horizon, and prints the score against the reference.

use slk_channel::LinkParams;
use slk_loop::{ControlConfig, Controller, LatentTarget, LatentWeight, TerminalCost, run_control};
use slk_sim::Scenario;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = std::path::PathBuf::from(args.next().ok_or("usage: latent_mpc RUN/models/UNIT [METHOD]")?);
    let method = args.next().unwrap_or_else(|| "proposed".into());
    let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let seed: u64 = name
        .split("_seed")
        .nth(1)
        .and_then(|s| s.split('_').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let base = ControlConfig { episodes: 10, seed, ..Default::default() };
    let variants: Vec<(&str, ControlConfig)> = vec![
        ("default", base),
        (
            "data-controller weights Q = diag(1,1,10,1), r = 0.01",
            ControlConfig { q_x: [1.0, 1.0, 10.0, 1.0], r: 0.01, ..base },
        ),
        ("data weights, r = 0.03", ControlConfig { q_x: [1.0, 1.0, 10.0, 1.0], r: 0.03, ..base }),
        ("data weights, r = 0.003", ControlConfig { q_x: [1.0, 1.0, 10.0, 1.0], r: 0.003, ..base }),
        ("data weights, N = 10", ControlConfig { q_x: [1.0, 1.0, 10.0, 1.0], r: 0.01, horizon: 10, ..base }),
        (
            "data weights, encoder weight",
            ControlConfig {
                q_x: [1.0, 1.0, 10.0, 1.0],
                r: 0.01,
                latent_weight: LatentWeight::Encoder,
                ..base
            },
        ),
        ("r = 0.1", ControlConfig { r: 0.1, ..base }),
        ("position weight 10", ControlConfig { q_x: [10.0, 0.1, 10.0, 0.1], ..base }),
        ("N = 50", ControlConfig { horizon: 50, ..base }),
        ("N = 5", ControlConfig { horizon: 5, ..base }),
        ("Gauss-Newton target", ControlConfig { latent_target: LatentTarget::GaussNewton, ..base }),
        ("stage terminal", ControlConfig { terminal: TerminalCost::Stage, ..base }),
        ("stage terminal, N = 10", ControlConfig { terminal: TerminalCost::Stage, horizon: 10, ..base }),
        ("stage terminal, N = 30", ControlConfig { terminal: TerminalCost::Stage, horizon: 30, ..base }),
        ("stage terminal, N = 50", ControlConfig { terminal: TerminalCost::Stage, horizon: 50, ..base }),
        ("encoder weight", ControlConfig { latent_weight: LatentWeight::Encoder, ..base }),
        ("position weight 3, data weights", ControlConfig { q_x: [3.0, 1.0, 10.0, 1.0], ..base }),
        ("position weight 10, data weights", ControlConfig { q_x: [10.0, 1.0, 10.0, 1.0], ..base }),
        ("data weights, r = 0.001", ControlConfig { r: 0.001, ..base }),
        ("data weights, N = 50", ControlConfig { horizon: 50, ..base }),
    ];
    let link = LinkParams::with_snr_db(15.0);
    print!("| variant |");
    for s in 1..=5 {
        print!(" system {s} |");
    }
    println!("\n|---|---|---|---|---|---|");
    for (label, cfg) in &variants {
        print!("| {label} |");
        for system in 1..=5u8 {
            let s = Scenario::paper(system)?;
            let bytes = std::fs::read(dir.join(format!("{method}_system{system}.slk")))?;
            let m = slk_core::Model::from_bytes(&bytes)?;
            let out = run_control(&s, Controller::LatentMpc(&m), &link, cfg)?;
            print!(" {:.2} |", out.score / out.reference_score.max(1e-9));
        }
        println!();
    }
    Ok(())
}
