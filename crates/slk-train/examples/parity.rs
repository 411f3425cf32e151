//! Writes reference values for the Python package's parity tests (crates/slk-py/tests): a
//! simulated data set, robustness signals, model outputs and closed-loop episodes of the
//! experiment (for the Gymnasium environment to replay), as JSON with round-trip floats.
//!
//! `cargo run -p slk-train --example parity -- OUT.json`

use slk_sim::{Dataset, DatasetConfig, Scenario};
use slk_stl::{Params, Trace};

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).ok_or("usage: parity OUT.json")?;
    // Trajectories: system 2, seed 7, 3 episodes with exploration.
    let cfg = DatasetConfig { trajectories: 3, train_frac: 1.0, validation_frac: 0.0, explore: true };
    let data = Dataset::generate(&Scenario::paper(2)?, &cfg, 7)?;
    let states: Vec<Vec<[f64; 4]>> = data.train.iter().map(|t| t.states.clone()).collect();
    let inputs: Vec<Vec<f64>> = data.train.iter().map(|t| t.inputs.clone()).collect();
    // Robustness on the first trajectory's position and angle.
    let formula =
        "always[0,20]((p < 1.0) && (theta < 0.3) && (theta > -0.3)) || eventually[5,40](p - 2 * theta > 0.8)";
    let f = slk_stl::parse(formula)?;
    let t0 = &data.train[0];
    let trace = Trace::new([
        ("p", t0.states.iter().map(|x| x[0]).collect::<Vec<_>>()),
        ("theta", t0.states.iter().map(|x| x[2]).collect::<Vec<_>>()),
    ])?;
    let rho = slk_stl::robustness(&f, &trace, &Params::new())?;
    let smooth = slk_stl::smooth_robustness(&f, &trace, &Params::new(), 5.0)?;
    // The committed model on the first trajectory's states.
    let model_path = concat!(env!("CARGO_MANIFEST_DIR"), "/../slk-core/models/sensor_d2.slk");
    let model = slk_core::Model::load(std::path::Path::new(model_path))?;
    let d = model.dims().d;
    let (mut z, mut z1, mut xd) = (vec![0f32; d], vec![0f32; d], [0f32; 4]);
    let (mut zs, mut z1s, mut xds) = (Vec::new(), Vec::new(), Vec::new());
    for (x, &u) in t0.states.iter().zip(&t0.inputs) {
        model.encode(&x.map(|v| v as f32), &mut z)?;
        model.predict(&z, &[u as f32], &mut z1)?;
        model.decode(&z1, &mut xd)?;
        zs.push(z.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
        z1s.push(z1.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
        xds.push(xd.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
    }
    // Episode 0 of the experiment's closed loop, one input a packet and no tracking (what an
    // agent of the Gymnasium environment sends): the DMDc floor on the state at 5 dB, and the
    // true LQR on the committed model's latent.
    let s3 = Scenario::paper(3)?;
    let dmdc_data = DatasetConfig { trajectories: 20, train_frac: 1.0, validation_frac: 0.0, explore: true };
    let dmdc = slk_loop::Dmdc::fit(&Dataset::generate(&s3, &dmdc_data, 7)?.train)?;
    let episodes = [
        (s3, slk_loop::Controller::DmdcMpc(&dmdc), false, 5.0, 7),
        (Scenario::paper(1)?, slk_loop::Controller::OracleLqr(&model), true, 5.0, 3),
    ]
    .into_iter()
    .map(|(scenario, controller, latent, snr_db, seed)| -> Result<_, Box<dyn std::error::Error>> {
        let link = slk_channel::LinkParams { mean_snr_db: snr_db, ..Default::default() };
        let cfg = slk_loop::ControlConfig {
            episodes: 1,
            packet_inputs: 1,
            tracking: false,
            seed,
            ..Default::default()
        };
        let s = slk_loop::run_control_recorded(&scenario, controller, &link, &cfg, true)?;
        let log = s.episode.ok_or("no episode recorded")?;
        Ok(serde_json::json!({
            "system": scenario.system.id, "snr_db": snr_db, "seed": seed, "latent": latent,
            "score": s.score, "states": log.states, "applied": log.applied, "uplink": log.uplink,
            "downlink": log.downlink, "sent": log.packets.iter().map(|p| p[0]).collect::<Vec<_>>(),
        }))
    })
    .collect::<Result<Vec<_>, _>>()?;
    let json = serde_json::json!({
        "trajectory": {"system": 2, "seed": 7, "trajectories": 3, "states": states, "inputs": inputs},
        "robustness": {"formula": formula, "values": rho, "smooth_temperature": 5.0, "smooth": smooth},
        "model": {"path": model_path, "z": zs, "z_next": z1s, "x_next": xds},
        "episodes": episodes,
    });
    std::fs::write(&out, serde_json::to_string(&json)?)?;
    Ok(())
}
