//! The sampled cart-pole plant: RK4 sub-steps, zero-order-hold input, saturation, process noise.

use nalgebra::{Matrix4, Vector4};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, non_negative, positive};
use crate::physics::dynamics::{Coefficients, Forced, State, upright_jacobian};
use crate::physics::params::CartPoleParams;
use crate::physics::rk4::rk4_step;

/// How the plant is sampled and disturbed (docs/plant.md); every field has the paper's default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Sampling period τ in s (default 0.1).
    pub tau: f64,
    /// RK4 sub-steps per sampling period (default 1, so the step is τ).
    pub substeps: u32,
    /// Process-noise standard deviation σ_s added to every state component per period (default 1e-3).
    pub process_noise_std: f64,
    /// Force limit per kg of total mass: u_max = this · (M + m) N (default 5).
    pub u_max_per_kg: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig { tau: 0.1, substeps: 1, process_noise_std: 1e-3, u_max_per_kg: 5.0 }
    }
}

impl SimConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        positive("tau", self.tau)?;
        if self.substeps == 0 {
            return Err(Error::InvalidParam { field: "substeps", value: 0.0, reason: "must be >= 1" });
        }
        non_negative("process_noise_std", self.process_noise_std)?;
        positive("u_max_per_kg", self.u_max_per_kg)?;
        Ok(())
    }
}

/// A cart-pole plant sampled with period τ: the true simulator of docs/plant.md.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartPole {
    params: CartPoleParams,
    coefficients: Coefficients,
    config: SimConfig,
    h: f64,
    u_max: f64,
}

/// Names of the state's components in errors.
const STATE_FIELDS: [&str; 4] =
    ["x[0] (cart position)", "x[1] (cart velocity)", "x[2] (pole angle)", "x[3] (angular velocity)"];

impl CartPole {
    /// Builds the plant; errors if the sampling configuration is invalid.
    pub fn new(params: CartPoleParams, config: SimConfig) -> Result<Self> {
        config.validate()?;
        Ok(CartPole {
            params,
            coefficients: Coefficients::new(&params),
            config,
            h: config.tau / f64::from(config.substeps),
            u_max: config.u_max_per_kg * params.total_mass(),
        })
    }

    /// Physical parameters.
    pub fn params(&self) -> &CartPoleParams {
        &self.params
    }
    /// Sampling configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }
    /// Force limit u_max (N).
    pub fn u_max(&self) -> f64 {
        self.u_max
    }
    /// Clips a force to [−u_max, u_max]; NaN is passed through so callers can detect it.
    #[inline]
    pub fn saturate(&self, u: f64) -> f64 {
        u.clamp(-self.u_max, self.u_max)
    }

    /// One noise-free sampling period: saturate `u`, hold it, integrate with RK4 sub-steps.
    #[inline]
    pub fn step(&self, x: &State, u: f64) -> State {
        let u = self.saturate(u);
        let f = Forced { coefficients: &self.coefficients, u };
        let mut y = rk4_step(&f, x, self.h);
        for _ in 1..self.config.substeps {
            y = rk4_step(&f, &y, self.h);
        }
        y
    }

    /// [`CartPole::step`] for inputs from outside: a non-finite state or input, or a finite one
    /// whose step overflows (e.g. an angular velocity of 1e200), is an error naming which.
    pub fn try_step(&self, x: &State, u: f64) -> Result<State> {
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidParam {
                field: STATE_FIELDS[i],
                value: x[i],
                reason: "must be finite",
            });
        }
        if !u.is_finite() {
            return Err(Error::InvalidParam { field: "u", value: u, reason: "must be finite" });
        }
        let y = self.step(x, u);
        if y.iter().all(|v| v.is_finite()) { Ok(y) } else { Err(Error::Diverged { step: 1 }) }
    }

    /// One sampling period with process noise `N(0, σ_s² I)` added at its end.
    #[inline]
    pub fn step_noisy<R: Rng + ?Sized>(&self, x: &State, u: f64, rng: &mut R) -> State {
        let mut y = self.step(x, u);
        let s = self.config.process_noise_std;
        if s > 0.0 {
            for yi in &mut y {
                let n: f64 = rng.sample(StandardNormal);
                *yi += s * n;
            }
        }
        y
    }

    /// Exact Jacobians `(A_d, B_d)` of the sampled map at an upright equilibrium `[p, 0, 0, 0]`, u = 0.
    ///
    /// At an equilibrium every RK4 stage sits at the same point, so the map's Jacobian is the
    /// RK4 polynomial of the continuous Jacobian, composed over the sub-steps.
    pub fn linearize_upright(&self) -> (Matrix4<f64>, Vector4<f64>) {
        let (ac, bc) = upright_jacobian(&self.params);
        let a = Matrix4::from_fn(|i, j| ac[i][j]);
        let b = Vector4::from_column_slice(&bc);
        let m = a * self.h;
        let m2 = m * m;
        let m3 = m2 * m;
        let id = Matrix4::identity();
        let t = id + m + m2 / 2.0 + m3 / 6.0 + m3 * m / 24.0;
        let s = (id + m / 2.0 + m2 / 6.0 + m3 / 24.0) * b * self.h;
        let (mut ad, mut bd) = (t, s);
        for _ in 1..self.config.substeps {
            bd = t * bd + s;
            ad = t * ad;
        }
        (ad, bd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::dynamics::{energy, momentum};

    fn plant(substeps: u32) -> CartPole {
        let p = CartPoleParams::new(1.0, 5.0, 0.2).unwrap();
        CartPole::new(p, SimConfig { substeps, ..SimConfig::default() }).unwrap()
    }

    #[test]
    fn config_validation_names_the_field() {
        let p = CartPoleParams::new(1.0, 5.0, 0.2).unwrap();
        for (cfg, field) in [
            (SimConfig { tau: 0.0, ..Default::default() }, "tau"),
            (SimConfig { substeps: 0, ..Default::default() }, "substeps"),
            (SimConfig { process_noise_std: -1.0, ..Default::default() }, "process_noise_std"),
            (SimConfig { u_max_per_kg: f64::NAN, ..Default::default() }, "u_max_per_kg"),
        ] {
            match CartPole::new(p, cfg) {
                Err(Error::InvalidParam { field: f, .. }) => assert_eq!(f, field),
                other => panic!("expected error on {field}, got {other:?}"),
            }
        }
    }

    #[test]
    fn saturation_limits_force() {
        let pl = plant(1);
        assert_eq!(pl.u_max(), 30.0);
        assert_eq!(pl.step(&[0.0; 4], 1e6), pl.step(&[0.0; 4], 30.0));
        assert_eq!(pl.step(&[0.0; 4], -1e6), pl.step(&[0.0; 4], -30.0));
    }

    #[test]
    fn discrete_linearisation_matches_finite_differences_of_the_step() {
        for sub in [1, 3] {
            let pl = plant(sub);
            let (a, b) = pl.linearize_upright();
            let x0 = [0.5, 0.0, 0.0, 0.0];
            let h = 1e-6;
            for j in 0..4 {
                let (mut xp, mut xm) = (x0, x0);
                xp[j] += h;
                xm[j] -= h;
                let (fp, fm) = (pl.step(&xp, 0.0), pl.step(&xm, 0.0));
                for i in 0..4 {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    assert!((a[(i, j)] - fd).abs() < 1e-6 * (1.0 + fd.abs()), "A[{i},{j}]");
                }
            }
            let (fp, fm) = (pl.step(&x0, h), pl.step(&x0, -h));
            for i in 0..4 {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                assert!((b[i] - fd).abs() < 1e-7 * (1.0 + fd.abs()), "B[{i}]");
            }
        }
    }

    #[test]
    fn substeps_conserve_energy_better() {
        let x0 = [0.0, 0.0, 0.5, 0.0];
        let drift = |sub| {
            let pl = plant(sub);
            let pp = *pl.params();
            let mut x = x0;
            for _ in 0..100 {
                x = pl.step(&x, 0.0);
            }
            ((energy(&pp, &x) - energy(&pp, &x0)).abs(), (momentum(&pp, &x) - momentum(&pp, &x0)).abs())
        };
        let (e1, _) = drift(1);
        let (e10, m10) = drift(10);
        assert!(e10 < e1, "{e10} vs {e1}");
        assert!(m10 < 1e-6, "momentum drift {m10}");
    }
}
