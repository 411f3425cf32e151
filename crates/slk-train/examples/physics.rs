//! The physical check of trained models: `cargo run --release -p slk-train --example physics --
//! RUN/models/UNIT` prints, per system and method, K_A's spectral radius against the plant's
//! and K_B against J_Ψ·B_d, for the trained pair and for the least-squares pair over the
//! model's encoding of that system's data (seed from the unit name).

use slk_sim::{Dataset, DatasetConfig, Scenario};
use slk_train::eval::{ControlConfig, least_squares_koopman, linear_check};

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
                "|   | latent MPC near x*: ρ(A_d + B_d K_x) = {rho_cl:.3}, K_x = {k:.2?}, LQR −K = {:.2?} |",
                lqr.map(|v| -v)
            );
        }
    }
    Ok(())
}
