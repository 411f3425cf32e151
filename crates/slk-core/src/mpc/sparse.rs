//! The sparse problem over latent states and inputs, `[u_0, z_1, u_1, z_2, …, u_{N−1}, z_N]`,
//! with the dynamics as equality rows: banded KKT whatever the model's conditioning.

use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::linalg::csc;
use super::{MpcConfig, MpcError};

/// Where u_t and z_t sit in the QP's variables `[u_0, z_1, u_1, z_2, …, u_{N−1}, z_N]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct QpLayout {
    d: usize,
    q: usize,
    n: usize,
}

impl QpLayout {
    /// Index of u_t's first component, t = 0..N−1.
    fn u(&self, t: usize) -> usize {
        t * (self.q + self.d)
    }

    /// Index of z_t's first component, t = 1..=N.
    fn z(&self, t: usize) -> usize {
        (t - 1) * (self.q + self.d) + self.q
    }

    /// Number of variables.
    fn len(&self) -> usize {
        self.n * (self.q + self.d)
    }
}

/// The sparse QP on a persistent Clarabel solver.
pub(super) struct SparseQp {
    a: Vec<f64>,
    q_z: Vec<f64>,
    q_n: Vec<f64>,
    layout: QpLayout,
    q_vec: Vec<f64>,
    b_vec: Vec<f64>,
    solver: DefaultSolver<f64>,
}

impl SparseQp {
    /// The QP of `(A, B)` with stage weight `q_z`, terminal weight `q_n` and the bounds of
    /// `cfg`. (Over 80 lines on purpose: the blocks in the order the layout lays them out.)
    #[allow(clippy::too_many_arguments)] // the problem's data, as Mpc::new receives it
    pub(super) fn new(
        a: &[f64],
        b: &[f64],
        q_z: &[f64],
        q_n: &[f64],
        d: usize,
        q: usize,
        cfg: &MpcConfig,
        settings: DefaultSettings<f64>,
    ) -> Result<SparseQp, MpcError> {
        let n = cfg.horizon;
        let layout = QpLayout { d, q, n };
        let nv = layout.len();
        let (ui, zi) = (|t| layout.u(t), |t| layout.z(t));

        // Cost: upper triangle of P.
        let mut pt = Vec::new();
        for t in 1..=n {
            let w = if t == n { q_n } else { q_z };
            for i in 0..d {
                for j in i..d {
                    pt.push((zi(t) + i, zi(t) + j, w[i * d + j] + w[j * d + i]));
                }
            }
        }
        for t in 0..n {
            let rate_terms = if t + 1 < n { 2.0 } else { 1.0 };
            for k in 0..q {
                pt.push((ui(t) + k, ui(t) + k, 2.0 * cfg.r + 2.0 * cfg.r_delta * rate_terms));
                if cfg.r_delta > 0.0 && t > 0 {
                    pt.push((ui(t - 1) + k, ui(t) + k, -2.0 * cfg.r_delta));
                }
            }
        }
        let p_mat = csc(nv, nv, pt);

        // Constraints: dynamics (zero cone), then input bounds and latent box (non-negative cone).
        let mut at = Vec::new();
        let mut row = 0;
        for t in 0..n {
            for i in 0..d {
                at.push((row + i, zi(t + 1) + i, 1.0));
                for k in 0..q {
                    at.push((row + i, ui(t) + k, -b[i * q + k]));
                }
                if t > 0 {
                    for j in 0..d {
                        at.push((row + i, zi(t) + j, -a[i * d + j]));
                    }
                }
            }
            row += d;
        }
        let n_eq = row;
        let mut b_vec = vec![0.0; n_eq];
        if cfg.u_max.is_finite() {
            for t in 0..n {
                for k in 0..q {
                    at.push((row, ui(t) + k, 1.0));
                    at.push((row + 1, ui(t) + k, -1.0));
                    b_vec.extend([cfg.u_max, cfg.u_max]);
                    row += 2;
                }
            }
        }
        if let Some((lo, hi)) = &cfg.latent_box {
            for t in 1..=n {
                for i in 0..d {
                    if hi[i].is_finite() {
                        at.push((row, zi(t) + i, 1.0));
                        b_vec.push(hi[i]);
                        row += 1;
                    }
                    if lo[i].is_finite() {
                        at.push((row, zi(t) + i, -1.0));
                        b_vec.push(-lo[i]);
                        row += 1;
                    }
                }
            }
        }
        let a_mat = csc(row, nv, at);
        let mut cones = vec![SupportedConeT::ZeroConeT(n_eq)];
        if row > n_eq {
            cones.push(SupportedConeT::NonnegativeConeT(row - n_eq));
        }
        let q_vec = vec![0.0; nv];
        let solver = DefaultSolver::new(&p_mat, &q_vec, &a_mat, &b_vec, &cones, settings)
            .map_err(|e| MpcError::Solver(format!("{e:?}")))?;
        Ok(SparseQp { a: a.to_vec(), q_z: q_z.to_vec(), q_n: q_n.to_vec(), layout, q_vec, b_vec, solver })
    }

    /// Solves from `z0`; on success writes the plan's inputs and latents.
    pub(super) fn solve(
        &mut self,
        z0: &[f64],
        u_prev: &[f64],
        target: &[f64],
        r_delta: f64,
        us: &mut Vec<f64>,
        zs: &mut Vec<f64>,
    ) -> Result<(SolverStatus, u32), MpcError> {
        let QpLayout { d, q, n } = self.layout;
        // Linear cost: −(W + Wᵀ) z* on every z_t (W = Q_z, the terminal weight at t = N),
        // −2 r_Δ u_prev on u_0.
        for i in 0..d {
            let lin = |w: &[f64]| -(0..d).map(|j| (w[i * d + j] + w[j * d + i]) * target[j]).sum::<f64>();
            let (stage, last) = (lin(&self.q_z), lin(&self.q_n));
            for t in 1..=n {
                self.q_vec[self.layout.z(t) + i] = if t == n { last } else { stage };
            }
        }
        for k in 0..q {
            self.q_vec[k] = -2.0 * r_delta * u_prev[k];
        }
        // Initial-state rows: z_1 − B u_0 = A z0.
        for i in 0..d {
            self.b_vec[i] = (0..d).map(|j| self.a[i * d + j] * z0[j]).sum();
        }
        self.solver.update_q(&self.q_vec).map_err(|e| MpcError::Solver(e.to_string()))?;
        self.solver.update_b(&self.b_vec).map_err(|e| MpcError::Solver(e.to_string()))?;
        self.solver.solve();
        let sol = &self.solver.solution;
        if matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            let l = self.layout;
            us.clear();
            zs.clear();
            for t in 0..n {
                us.extend_from_slice(&sol.x[l.u(t)..l.u(t) + q]);
                zs.extend_from_slice(&sol.x[l.z(t + 1)..l.z(t + 1) + d]);
            }
        }
        Ok((sol.status, sol.iterations))
    }
}
