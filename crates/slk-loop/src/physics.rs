//! A Koopman model's physical check: near the target, the latent pair (K_A, K_B) should be the
//! plant's discrete linearisation seen through the encoder, `K_A ≈ J_Ψ A_d J_Ψ⁻¹` and
//! `K_B ≈ J_Ψ B_d` (J_Ψ the encoder's Jacobian at x*, J_Ψ⁻¹ the decoder's at z* = Ψ(x*)).
//! Also the least-squares latent pair over a model's own encoding of data (the Korda–Mezić
//! fit on a learned lifting), which a controller may plan with instead of the trained pair.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use slk_core::Model;
use slk_sim::Scenario;

use crate::error::{Error, Result};
use crate::{ControlConfig, TerminalCost};
use slk_core::mpc::{MpcConfig, Terminal};

/// The latent spectrum and input direction of a model against the true linearisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearCheck {
    /// Spectral radius of the plant's A_d at the target.
    pub true_radius: f64,
    /// Spectral radius of the model's K_A.
    pub model_radius: f64,
    /// Spectral radius of J_Ψ A_d J_Ψ⁻¹ (the true dynamics through the model's coordinates).
    pub mapped_radius: f64,
    /// ‖K_B‖ / ‖J_Ψ B_d‖.
    pub input_gain_ratio: f64,
    /// cos∠(K_B, J_Ψ B_d).
    pub input_cosine: f64,
    /// K_B (d).
    pub k_b: Vec<f64>,
    /// J_Ψ B_d (d).
    pub mapped_b: Vec<f64>,
    /// The state-feedback gain the latent MPC applies near the target, `K_x = K_z J_Ψ`
    /// (probed through its unconstrained step: u ≈ K_x (x − x*)).
    pub latent_mpc_gain: [f64; 4],
    /// `ρ(A_d + B_d K_x)`: below 1 the latent MPC stabilises the true plant near the target.
    pub latent_mpc_radius: f64,
}

fn radius(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues().iter().map(|c| c.norm()).fold(0.0, f64::max)
}

/// The encoder's Jacobian at `x` (d × p) by central differences in f64 around f32 evaluations.
pub fn encoder_jacobian(model: &Model, x: &[f64; 4]) -> Result<DMatrix<f64>> {
    let d = model.dims().d;
    let mut jac = DMatrix::zeros(d, 4);
    let (mut zp, mut zm) = (vec![0f32; d], vec![0f32; d]);
    for j in 0..4 {
        let h = 1e-3 * x[j].abs().max(1.0);
        let (mut xp, mut xm) = (x.map(|v| v as f32), x.map(|v| v as f32));
        xp[j] = (x[j] + h) as f32;
        xm[j] = (x[j] - h) as f32;
        model.encode(&xp, &mut zp)?;
        model.encode(&xm, &mut zm)?;
        let step = f64::from(xp[j]) - f64::from(xm[j]);
        for i in 0..d {
            jac[(i, j)] = (f64::from(zp[i]) - f64::from(zm[i])) / step;
        }
    }
    Ok(jac)
}

/// The physical check of `model` on `scenario` at its target, with the latent MPC of `control`.
pub fn linear_check(model: &Model, scenario: &Scenario, control: &ControlConfig) -> Result<LinearCheck> {
    let dims = model.dims();
    let d = dims.d;
    let rf = scenario.rule_follower()?;
    let xs = scenario.setpoint();
    let (ad, bd) = rf.plant.linearize_upright();
    let ad = DMatrix::from_fn(4, 4, |i, j| ad[(i, j)]);
    let bd = DVector::from_fn(4, |i, _| bd[i]);
    let j_enc = encoder_jacobian(model, &xs)?;
    let mut z_star = vec![0f32; d];
    model.encode(&xs.map(|v| v as f32), &mut z_star)?;
    let mut jd = vec![0f32; 4 * d];
    model.decoder_jacobian(&z_star, &mut jd)?;
    let j_dec = DMatrix::from_fn(4, d, |i, j| f64::from(jd[i * d + j]));
    let k_a = DMatrix::from_fn(d, d, |i, j| f64::from(model.koopman_a()[i * d + j]));
    let k_b = DVector::from_fn(d, |i, _| f64::from(model.koopman_b()[i]));
    let mapped_a = &j_enc * &ad * &j_dec;
    let mapped_b = &j_enc * &bd;
    let (nb, nm) = (k_b.norm(), mapped_b.norm());
    let latent_mpc_gain = latent_mpc_gain(model, scenario, control)?;
    let kx = DMatrix::from_row_slice(1, 4, &latent_mpc_gain);
    let latent_mpc_radius = radius(&(&ad + &bd * kx));
    Ok(LinearCheck {
        latent_mpc_gain,
        latent_mpc_radius,
        true_radius: radius(&ad),
        model_radius: radius(&k_a),
        mapped_radius: radius(&mapped_a),
        input_gain_ratio: if nm > 0.0 { nb / nm } else { f64::NAN },
        input_cosine: if nb > 0.0 && nm > 0.0 { k_b.dot(&mapped_b) / (nb * nm) } else { f64::NAN },
        k_b: k_b.iter().copied().collect(),
        mapped_b: mapped_b.iter().copied().collect(),
    })
}

/// The state-feedback gain of the latent MPC of `control` near the target, by differences of
/// its unconstrained first input (the input bound lifted so that the local law shows).
/// The latent MPC's local state feedback du/dx at the set-point (finite differences through
/// the encoder); it needs the model and the controller's weights only.
pub fn latent_mpc_gain(model: &Model, scenario: &Scenario, control: &ControlConfig) -> Result<[f64; 4]> {
    let xs = scenario.setpoint();
    let cfg = MpcConfig {
        horizon: control.horizon,
        r: control.r,
        r_delta: control.r_delta,
        tol_gap: control.mpc_tol_gap,
        terminal: match control.terminal {
            TerminalCost::Stage => Terminal::Stage,
            TerminalCost::Riccati => Terminal::Riccati,
        },
        ..Default::default()
    };
    let mut mpc = crate::latent_mpc(model, &xs, control, cfg)?;
    let d = model.dims().d;
    let mut z = vec![0f32; d];
    let mut u_of = |x: &[f64; 4]| -> Result<f64> {
        model.encode(&x.map(|v| v as f32), &mut z)?;
        let zf: Vec<f64> = z.iter().map(|&v| f64::from(v)).collect();
        Ok(mpc.step(&zf, &[0.0])?.u[0])
    };
    let u0 = u_of(&xs)?;
    let mut k = [0.0; 4];
    for (j, kj) in k.iter_mut().enumerate() {
        let h = 1e-3;
        let mut x = xs;
        x[j] += h;
        *kj = (u_of(&x)? - u0) / h;
    }
    Ok(k)
}

/// The latent weight that makes the latent cost the state cost seen through the encoder:
/// `Q_z = J⁺ᵀ diag(q_x) J⁺`, J = J_Ψ(x*) (d × p) and J⁺ its pseudo-inverse (p × d), so that
/// `(z − z*)ᵀ Q_z (z − z*) ≈ (x − x*)ᵀ Q_x (x − x*)` for z = Ψ(x) near the target.
pub fn encoder_weight(model: &Model, x_star: &[f64; 4], q_x: &[f64; 4]) -> Result<Vec<f64>> {
    let j = encoder_jacobian(model, x_star)?;
    let d = j.nrows();
    let pinv = j.clone().pseudo_inverse(1e-12).map_err(|e| Error::Data(format!("encoder Jacobian: {e}")))?;
    let q = DMatrix::from_diagonal(&DVector::from_column_slice(q_x));
    let w = pinv.transpose() * q * &pinv;
    Ok((0..d * d).map(|k| 0.5 * (w[(k / d, k % d)] + w[(k % d, k / d)])).collect())
}
