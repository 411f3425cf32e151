//! The physical check of trained models: `cargo run --release -p slk-train --example physics --
//! RUN/models/UNIT` prints, per system and method, K_A's spectral radius against the plant's
//! and K_B against J_Ψ·B_d, for the trained pair and for the least-squares pair over the
//! model's encoding of that system's data (seed from the unit name).

use slk_loop::{ControlConfig, linear_check};
use slk_model::train::least_squares_koopman;
use slk_sim::{Dataset, DatasetConfig, Scenario};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).ok_or("usage: physics RUN/models/UNIT")?);
    let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let seed: u64 = name
        .split("_seed")
        .nth(1)
        .and_then(|s| s.split('_').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    println!(
        "| system | method | ρ(A_d) | ρ(K_A) | ρ(J A J⁻¹) | ‖K_B‖/‖JB‖ | cos | LS ρ | LS ‖B‖/‖JB‖ | LS cos |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for system in 1..=5u8 {
        let s = Scenario::paper(system)?;
        let data = Dataset::generate(&s, &DatasetConfig::default(), seed)?;
        for method in ["proposed", "proposed-per-system", "individual"] {
            let path = dir.join(format!("{method}_system{system}.slk"));
            let Ok(bytes) = std::fs::read(&path) else { continue };
            let m = slk_core::Model::from_bytes(&bytes)?;
            let c = linear_check(&m, &s, &ControlConfig::default())?;
            let (a, b) = least_squares_koopman(&m, &data.train, 1e-9)?;
            let d = m.dims().d;
            let am = nalgebra::DMatrix::from_row_slice(d, d, &a);
            let rho = am.complex_eigenvalues().iter().map(|c| c.norm()).fold(0.0, f64::max);
            let nb = b.iter().map(|v| v * v).sum::<f64>().sqrt();
            let nm = c.mapped_b.iter().map(|v| v * v).sum::<f64>().sqrt();
            let cos = b.iter().zip(&c.mapped_b).map(|(x, y)| x * y).sum::<f64>() / (nb * nm);
            println!(
                "| {system} | {method} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {rho:.3} | {:.2} | {cos:.2} |",
                c.true_radius,
                c.model_radius,
                c.mapped_radius,
                c.input_gain_ratio,
                c.input_cosine,
                nb / nm
            );
            let (rho_cl, k) = (c.latent_mpc_radius, c.latent_mpc_gain);
            let lqr = s.rule_follower()?.lqr.gain();
            println!(
                "|   | latent MPC near x*: ρ(A_d + B_d K_x) = {rho_cl:.3} (planning with the true pair: {:.3}), K_x = {k:.2?}, LQR −K = {:.2?} |",
                true_pair_radius(&m, &s)?,
                lqr.map(|v| -v)
            );
        }
    }
    Ok(())
}

/// The latent MPC's local gain when it plans with the plant's true linearisation seen through
/// the encoder (`J A_d J⁻¹`, `J B_d`) instead of the model's pair: isolates the model's
/// dynamics from the cost and the coordinates.
fn true_pair_radius(m: &slk_core::Model, s: &Scenario) -> Result<f64, Box<dyn std::error::Error>> {
    use slk_core::mpc::{Mpc, MpcConfig, Terminal};
    let rf = s.rule_follower()?;
    let xs = s.setpoint();
    let (ad, bd) = rf.plant.linearize_upright();
    let j = slk_loop::encoder_jacobian(m, &xs)?;
    let d = j.nrows();
    let pinv = j.clone().pseudo_inverse(1e-12).map_err(|e| e.to_string())?;
    let ad = nalgebra::DMatrix::from_fn(4, 4, |i, k| ad[(i, k)]);
    let bd = nalgebra::DMatrix::from_fn(4, 1, |i, _| bd[i]);
    let a = &j * &ad * &pinv;
    let b = &j * &bd;
    let q_z = slk_loop::encoder_weight(m, &xs, &[1.0, 0.1, 10.0, 0.1])?;
    let cfg = MpcConfig { horizon: 20, r: 1e-3, terminal: Terminal::Riccati, ..Default::default() };
    let av: Vec<f64> = (0..d * d).map(|k| a[(k / d, k % d)]).collect();
    let bv: Vec<f64> = (0..d).map(|k| b[(k, 0)]).collect();
    let mut mpc = Mpc::new(&av, &bv, &q_z, d, 1, cfg)?;
    let mut z = vec![0f32; d];
    m.encode(&xs.map(|v| v as f32), &mut z)?;
    let zs: Vec<f64> = z.iter().map(|&v| f64::from(v)).collect();
    mpc.set_target(&zs)?;
    let mut k = [0.0; 4];
    let u0 = mpc.step(&zs, &[0.0])?.u[0];
    for jx in 0..4 {
        let mut x = xs;
        x[jx] += 1e-3;
        m.encode(&x.map(|v| v as f32), &mut z)?;
        let zf: Vec<f64> = z.iter().map(|&v| f64::from(v)).collect();
        k[jx] = (mpc.step(&zf, &[0.0])?.u[0] - u0) / 1e-3;
    }
    let (ad0, bd0) = rf.plant.linearize_upright();
    let cl = ad0 + bd0 * nalgebra::RowVector4::from_row_slice(&k);
    Ok(cl.complex_eigenvalues().iter().map(|c| c.norm()).fold(0.0, f64::max))
}
