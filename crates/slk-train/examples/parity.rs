//! Writes reference values for the Python package's parity tests (crates/slk-py/tests): a
//! simulated data set, robustness signals and model outputs, as JSON with round-trip floats.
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
    let json = serde_json::json!({
        "trajectory": {"system": 2, "seed": 7, "trajectories": 3, "states": states, "inputs": inputs},
        "robustness": {"formula": formula, "values": rho, "smooth_temperature": 5.0, "smooth": smooth},
        "model": {"path": model_path, "z": zs, "z_next": z1s, "x_next": xds},
    });
    std::fs::write(&out, serde_json::to_string(&json)?)?;
    Ok(())
}
