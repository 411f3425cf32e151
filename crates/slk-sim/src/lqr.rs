//! Discrete-time LQR on the upright linearisation, Riccati solved by fixed-point iteration.

use nalgebra::{Matrix4, RowVector4, Vector4};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, non_negative, positive};
use crate::physics::dynamics::State;
use crate::physics::plant::CartPole;

/// LQR weights and solver settings (docs/plant.md defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LqrConfig {
    /// Diagonal of the state weight Q for `[p, v, θ, ω]` (default `[1, 1, 10, 1]`).
    pub q: [f64; 4],
    /// Input weight R (default 0.01).
    pub r: f64,
    /// Convergence threshold on max |ΔP| relative to 1 + max |P| (default 1e-10).
    pub tolerance: f64,
    /// Iteration cap before giving up (default 100 000).
    pub max_iterations: usize,
}

impl Default for LqrConfig {
    fn default() -> Self {
        LqrConfig { q: [1.0, 1.0, 10.0, 1.0], r: 0.01, tolerance: 1e-10, max_iterations: 100_000 }
    }
}

impl LqrConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        const Q: [&str; 4] = ["q[0]", "q[1]", "q[2]", "q[3]"];
        for (name, &q) in Q.iter().zip(&self.q) {
            non_negative(name, q)?;
        }
        positive("r", self.r)?;
        positive("tolerance", self.tolerance)?;
        if self.max_iterations == 0 {
            return Err(Error::InvalidParam { field: "max_iterations", value: 0.0, reason: "must be >= 1" });
        }
        Ok(())
    }
}

/// A state-feedback law `u = −K (x − x*)` with its design data.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    gain: [f64; 4],
    setpoint: State,
    a: Matrix4<f64>,
    b: Vector4<f64>,
    riccati: Matrix4<f64>,
    iterations: usize,
}

impl Lqr {
    /// Designs the LQR of the pair `(A, B)` regulating to `setpoint`.
    pub fn design(a: Matrix4<f64>, b: Vector4<f64>, setpoint: State, cfg: &LqrConfig) -> Result<Self> {
        cfg.validate()?;
        let q = Matrix4::from_diagonal(&Vector4::from_column_slice(&cfg.q));
        let mut p = q;
        let mut change = f64::INFINITY;
        for it in 1..=cfg.max_iterations {
            let (k, next) = riccati_step(&a, &b, &q, cfg.r, &p);
            change = (next - p).amax();
            p = next;
            if !change.is_finite() {
                break;
            }
            if change <= cfg.tolerance * (1.0 + p.amax()) {
                return Ok(Lqr {
                    gain: [k[0], k[1], k[2], k[3]],
                    setpoint,
                    a,
                    b,
                    riccati: p,
                    iterations: it,
                });
            }
        }
        Err(Error::RiccatiNotConverged { iterations: cfg.max_iterations, last_change: change })
    }

    /// Designs the LQR of the plant's upright linearisation at cart position `beta`.
    pub fn for_plant(plant: &CartPole, beta: f64, cfg: &LqrConfig) -> Result<Self> {
        crate::error::finite("beta", beta)?;
        let (a, b) = plant.linearize_upright();
        Self::design(a, b, [beta, 0.0, 0.0, 0.0], cfg)
    }

    /// The gain row K.
    pub fn gain(&self) -> [f64; 4] {
        self.gain
    }
    /// The set-point x*.
    pub fn setpoint(&self) -> State {
        self.setpoint
    }
    /// The Riccati solution P.
    pub fn riccati(&self) -> &Matrix4<f64> {
        &self.riccati
    }
    /// Iterations the Riccati recursion took.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// The (unsaturated) control `u = −K (x − x*)`.
    #[inline]
    pub fn control(&self, x: &State) -> f64 {
        -self.gain.iter().zip(x).zip(&self.setpoint).map(|((k, x), s)| k * (x - s)).sum::<f64>()
    }

    /// Spectral radius of the closed loop `A − B K` of the design model.
    pub fn closed_loop_spectral_radius(&self) -> f64 {
        let k = RowVector4::from_row_slice(&self.gain);
        let acl = self.a - self.b * k;
        acl.complex_eigenvalues().iter().map(|e| e.norm()).fold(0.0, f64::max)
    }
}

/// One Riccati update: the gain for P and the next P.
fn riccati_step(
    a: &Matrix4<f64>,
    b: &Vector4<f64>,
    q: &Matrix4<f64>,
    r: f64,
    p: &Matrix4<f64>,
) -> (RowVector4<f64>, Matrix4<f64>) {
    let pb = p * b;
    let s = r + b.dot(&pb);
    let k = (pb.transpose() * a) / s;
    let next = q + a.transpose() * p * (a - b * k);
    (k, (next + next.transpose()) * 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::params::CartPoleParams;
    use crate::physics::plant::SimConfig;

    #[test]
    fn solution_satisfies_the_dare() {
        let pl = CartPole::new(CartPoleParams::new(1.0, 5.0, 0.2).unwrap(), SimConfig::default()).unwrap();
        let cfg = LqrConfig::default();
        let lqr = Lqr::for_plant(&pl, 0.0, &cfg).unwrap();
        let (a, b) = pl.linearize_upright();
        let q = Matrix4::from_diagonal(&Vector4::from_column_slice(&cfg.q));
        let (_, next) = riccati_step(&a, &b, &q, cfg.r, lqr.riccati());
        let resid = (next - lqr.riccati()).amax() / lqr.riccati().amax();
        assert!(resid < 1e-9, "DARE residual {resid}");
        assert!(lqr.closed_loop_spectral_radius() < 1.0);
        // Open loop is unstable, so the design did something.
        let open = a.complex_eigenvalues().iter().map(|e| e.norm()).fold(0.0, f64::max);
        assert!(open > 1.0);
    }

    #[test]
    fn bad_weights_and_non_convergence_are_errors() {
        let pl = CartPole::new(CartPoleParams::new(1.0, 5.0, 0.2).unwrap(), SimConfig::default()).unwrap();
        let bad = LqrConfig { r: 0.0, ..Default::default() };
        assert!(matches!(Lqr::for_plant(&pl, 0.0, &bad), Err(Error::InvalidParam { field: "r", .. })));
        let bad = LqrConfig { q: [1.0, -1.0, 1.0, 1.0], ..Default::default() };
        assert!(matches!(Lqr::for_plant(&pl, 0.0, &bad), Err(Error::InvalidParam { field: "q[1]", .. })));
        let short = LqrConfig { max_iterations: 2, ..Default::default() };
        assert!(matches!(Lqr::for_plant(&pl, 0.0, &short), Err(Error::RiccatiNotConverged { .. })));
        assert!(Lqr::for_plant(&pl, f64::NAN, &LqrConfig::default()).is_err());
    }
}
