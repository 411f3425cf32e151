//! Latent model-predictive control on Clarabel (docs/control.md), as a sparse QP over latent states
//! and inputs whose structure is built once; each step only rewrites the initial-state rows,
//! and the linear cost when the target or the rate penalty's previous input changes.
//!
//! Horizon N, variables ordered `[u_0, z_1, u_1, z_2, …, u_{N−1}, z_N]`:
//!
//! ```text
//! minimise  Σ_{t=1..N} (z_t − z*)ᵀ Q_z (z_t − z*) + Σ_{t=0..N−1} r ‖u_t‖² + r_Δ ‖u_t − u_{t−1}‖²
//! s.t.      z_{t+1} = A z_t + B u_t,  z_0 given,  |u_t| ≤ u_max,  z_lo ≤ z_t ≤ z_hi (optional)
//! ```
//!
//! Clarabel is an interior-point solver and takes no primal–dual warm start: what carries over
//! between steps is the solver itself, with its equilibration, KKT structure and symbolic
//! factorisation; only `q` and `b` are overwritten in place. A failed solve applies the
//! configured fallback (by default the previous input).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use crate::model::Model;

/// What to apply when the solver fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fallback {
    /// The previous input (default).
    #[default]
    Hold,
    /// Zero force.
    Zero,
}

/// The weight on the last predicted state z_N.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Terminal {
    /// Q_z, as every other stage (default; the finite-horizon problem as written).
    #[default]
    Stage,
    /// The stabilising solution P of the discrete Riccati equation of (A, B, Q_z, r): the
    /// unconstrained infinite-horizon cost-to-go, so that the unconstrained MPC is the
    /// infinite-horizon LQR at every horizon and short horizons do not give up on an unstable
    /// model. The rate penalty is not part of P.
    Riccati,
}

/// MPC settings; every field documents its default.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcConfig {
    /// Horizon N (default 20).
    pub horizon: usize,
    /// Input weight r (default 1e-3).
    pub r: f64,
    /// Input-rate weight r_Δ (default 0: no rate penalty, no rate terms in the QP).
    pub r_delta: f64,
    /// Symmetric input bound |u| ≤ u_max per component (default ∞: unbounded, no rows).
    pub u_max: f64,
    /// Optional latent box `(z_lo, z_hi)` for every predicted state (default none).
    pub latent_box: Option<(Vec<f64>, Vec<f64>)>,
    /// Interior-point iteration cap (default 50).
    pub max_iter: u32,
    /// Absolute and relative duality-gap tolerance (default 1e-8, Clarabel's own).
    pub tol_gap: f64,
    /// Input applied when a solve fails (default [`Fallback::Hold`]).
    pub fallback: Fallback,
    /// Clarabel's iterative refinement of each KKT solve (default false: at these sizes it
    /// costs about 40 % of the solve, and the unconstrained solution still matches the LQR
    /// to 1e-6 without it; turn it on for badly conditioned latent models).
    pub refine: bool,
    /// Weight on the last predicted state (default [`Terminal::Stage`]).
    pub terminal: Terminal,
    /// Exact fast path (default true): when the unconstrained optimum, precomputed in
    /// condensed form, satisfies the input bounds it is the QP's solution and no
    /// interior-point solve runs. Off when a latent box is set.
    pub fast_path: bool,
}

impl Default for MpcConfig {
    fn default() -> Self {
        MpcConfig {
            horizon: 20,
            r: 1e-3,
            r_delta: 0.0,
            u_max: f64::INFINITY,
            latent_box: None,
            max_iter: 50,
            tol_gap: 1e-8,
            fallback: Fallback::Hold,
            refine: false,
            terminal: Terminal::Stage,
            fast_path: true,
        }
    }
}

/// How one solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpcStatus {
    /// Solved to tolerance.
    Solved,
    /// Solved to Clarabel's reduced tolerance; the input is used.
    AlmostSolved,
    /// Iteration or time limit reached; the fallback input is used.
    MaxIterations,
    /// The constraints cannot be met (primal infeasible); the fallback input is used.
    Infeasible,
    /// Numerical trouble or insufficient progress; the fallback input is used.
    NumericalError,
}

impl MpcStatus {
    /// Whether the solver's input is used (rather than the fallback).
    pub fn is_ok(self) -> bool {
        matches!(self, MpcStatus::Solved | MpcStatus::AlmostSolved)
    }
}

/// Set-up errors: bad dimensions or values, or a solver that refused the problem.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum MpcError {
    /// A matrix or vector has the wrong length.
    Length {
        /// The argument.
        what: &'static str,
        /// Length needed.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A setting is out of range.
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// A value is NaN or infinite.
    NonFinite {
        /// The argument.
        what: &'static str,
        /// Index of the first bad value.
        index: usize,
    },
    /// The model could not give the latent target or Jacobian.
    Model(crate::ModelError),
    /// Clarabel rejected the problem data.
    Solver(String),
}

impl core::fmt::Display for MpcError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MpcError::Length { what, expected, got } => {
                write!(f, "`{what}` has length {got}, expected {expected}")
            }
            MpcError::InvalidConfig { field, reason } => write!(f, "invalid MPC setting `{field}`: {reason}"),
            MpcError::NonFinite { what, index } => write!(f, "`{what}[{index}]` is not finite"),
            MpcError::Model(e) => write!(f, "model: {e}"),
            MpcError::Solver(s) => write!(f, "Clarabel: {s}"),
        }
    }
}

impl std::error::Error for MpcError {}

/// The result of one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcStep {
    /// The input to apply now (solver's u_0, or the fallback).
    pub u: Vec<f64>,
    /// How the solve ended.
    pub status: MpcStatus,
    /// Interior-point iterations taken.
    pub iterations: u32,
}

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

/// A latent MPC controller with a persistent Clarabel solver.
pub struct Mpc {
    d: usize,
    q: usize,
    n: usize,
    cfg: MpcConfig,
    a: Vec<f64>,
    b_mat: Vec<f64>,
    q_z: Vec<f64>,
    q_n: Vec<f64>,
    target: Vec<f64>,
    q_vec: Vec<f64>,
    b_vec: Vec<f64>,
    solver: DefaultSolver<f64>,
    layout: QpLayout,
    failures: u64,
    fast: Option<Condensed>,
    fast_steps: u64,
    /// The last solve's inputs (N × q) and latents (N × d) when the fast path served it.
    fast_plan: Option<(Vec<f64>, Vec<f64>)>,
}

/// The unconstrained optimum in condensed form, `U = K z0 + k + K_u u_prev` (U the N·q
/// inputs), and the prediction matrices to roll the plan forward.
#[derive(Debug, Clone)]
struct Condensed {
    /// −H⁻¹ F, (N·q) × d.
    k_z: Vec<f64>,
    /// −H⁻¹ g(z*), N·q (rebuilt when the target changes).
    k_0: Vec<f64>,
    /// H⁻¹ times the rate term's column of u_prev, (N·q) × q.
    k_u: Vec<f64>,
    /// −H⁻¹ applied to the target part: k_0 = k_t · z*, (N·q) × d.
    k_t: Vec<f64>,
}

/// Lower Cholesky factor of the n × n symmetric positive-definite `h`, or None.
fn cholesky(h: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = h[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    Some(l)
}

/// Solves `L Lᵀ x = b` in place for every column of the n × m matrix `b` (row-major).
fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64], m: usize) {
    for c in 0..m {
        for i in 0..n {
            let s: f64 = (0..i).map(|k| l[i * n + k] * b[k * m + c]).sum();
            b[i * m + c] = (b[i * m + c] - s) / l[i * n + i];
        }
        for i in (0..n).rev() {
            let s: f64 = (i + 1..n).map(|k| l[k * n + i] * b[k * m + c]).sum();
            b[i * m + c] = (b[i * m + c] - s) / l[i * n + i];
        }
    }
}

impl Condensed {
    /// The condensed unconstrained problem of `(A, B)` with stage weight `q_z`, terminal
    /// weight `q_n`, horizon n; None when its Hessian is not positive definite (r = 0 with a
    /// degenerate B, say), in which case every step goes to the QP. (Over 80 lines on purpose:
    /// the prediction matrices, the Hessian and its Cholesky factor, built in the order the
    /// condensed problem is written in docs/control.md.)
    #[allow(clippy::too_many_arguments)] // the problem's data, as Mpc::new receives it
    fn new(
        a: &[f64],
        b: &[f64],
        q_z: &[f64],
        q_n: &[f64],
        d: usize,
        q: usize,
        n: usize,
        cfg: &MpcConfig,
    ) -> Option<Self> {
        let nu = n * q;
        // Γ_t (d × nu): z_t = Φ_t z0 + Γ_t U, Φ_t = A^t.
        let mut phi = vec![vec![0.0; d * d]; n + 1];
        for i in 0..d {
            phi[0][i * d + i] = 1.0;
        }
        for t in 1..=n {
            for i in 0..d {
                for j in 0..d {
                    phi[t][i * d + j] = (0..d).map(|k| a[i * d + k] * phi[t - 1][k * d + j]).sum();
                }
            }
        }
        let mut gamma = vec![vec![0.0; d * nu]; n + 1];
        for t in 1..=n {
            for s in 0..t {
                // A^{t−1−s} B into the columns of u_s.
                let p = &phi[t - 1 - s];
                for i in 0..d {
                    for k in 0..q {
                        gamma[t][i * nu + s * q + k] = (0..d).map(|m| p[i * d + m] * b[m * q + k]).sum();
                    }
                }
            }
        }
        let sym =
            |w: &[f64]| -> Vec<f64> { (0..d * d).map(|x| 0.5 * (w[x] + w[(x % d) * d + x / d])).collect() };
        let (ws, wn) = (sym(q_z), sym(q_n));
        // H = Σ Γᵀ W Γ + R, F = Σ Γᵀ W Φ, G = Σ Γᵀ W (for the target: g = −G z*).
        let mut h = vec![0.0; nu * nu];
        let mut f = vec![0.0; nu * d];
        let mut g = vec![0.0; nu * d];
        for t in 1..=n {
            let w = if t == n { &wn } else { &ws };
            // WΓ (d × nu) and WΦ (d × d).
            let mut wg = vec![0.0; d * nu];
            let mut wp = vec![0.0; d * d];
            for i in 0..d {
                for c in 0..nu {
                    wg[i * nu + c] = (0..d).map(|m| w[i * d + m] * gamma[t][m * nu + c]).sum();
                }
                for c in 0..d {
                    wp[i * d + c] = (0..d).map(|m| w[i * d + m] * phi[t][m * d + c]).sum();
                }
            }
            for r in 0..nu {
                for c in 0..nu {
                    h[r * nu + c] += (0..d).map(|m| gamma[t][m * nu + r] * wg[m * nu + c]).sum::<f64>();
                }
                for c in 0..d {
                    f[r * d + c] += (0..d).map(|m| gamma[t][m * nu + r] * wp[m * d + c]).sum::<f64>();
                    g[r * d + c] += (0..d).map(|m| gamma[t][m * nu + r] * w[m * d + c]).sum::<f64>();
                }
            }
        }
        for s in 0..n {
            let rate_terms = if s + 1 < n { 2.0 } else { 1.0 };
            for k in 0..q {
                let i = s * q + k;
                h[i * nu + i] += cfg.r + cfg.r_delta * rate_terms;
                if s > 0 {
                    let j = (s - 1) * q + k;
                    h[i * nu + j] -= cfg.r_delta;
                    h[j * nu + i] -= cfg.r_delta;
                }
            }
        }
        let l = cholesky(&h, nu)?;
        // K = −H⁻¹ F; K_t = H⁻¹ G (so k_0 = K_t z*); K_u = H⁻¹ E with E the r_Δ u_prev column on u_0.
        let mut k_z = f;
        cholesky_solve(&l, nu, &mut k_z, d);
        k_z.iter_mut().for_each(|v| *v = -*v);
        let mut k_t = g;
        cholesky_solve(&l, nu, &mut k_t, d);
        let mut k_u = vec![0.0; nu * q];
        for k in 0..q {
            k_u[k * q + k] = cfg.r_delta;
        }
        cholesky_solve(&l, nu, &mut k_u, q);
        let fin = |v: &[f64]| v.iter().all(|x| x.is_finite());
        (fin(&k_z) && fin(&k_t) && fin(&k_u)).then(|| Condensed { k_z, k_0: vec![0.0; nu], k_u, k_t })
    }

    fn set_target(&mut self, z_star: &[f64], d: usize) {
        for (r, k0) in self.k_0.iter_mut().enumerate() {
            *k0 = (0..d).map(|c| self.k_t[r * d + c] * z_star[c]).sum();
        }
    }

    /// The unconstrained optimum U for `z0` and `u_prev`.
    fn inputs(&self, z0: &[f64], u_prev: &[f64], out: &mut Vec<f64>) {
        let (d, q) = (z0.len(), u_prev.len());
        out.clear();
        out.extend(self.k_0.iter().enumerate().map(|(r, &k0)| {
            k0 + (0..d).map(|c| self.k_z[r * d + c] * z0[c]).sum::<f64>()
                + (0..q).map(|c| self.k_u[r * q + c] * u_prev[c]).sum::<f64>()
        }));
    }
}

impl core::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Mpc")
            .field("d", &self.d)
            .field("q", &self.q)
            .field("horizon", &self.n)
            .field("failures", &self.failures)
            .finish_non_exhaustive()
    }
}

fn check_len(what: &'static str, v: &[f64], expected: usize) -> Result<(), MpcError> {
    if v.len() != expected {
        return Err(MpcError::Length { what, expected, got: v.len() });
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(MpcError::NonFinite { what, index }),
        None => Ok(()),
    }
}

/// Column-compressed matrix from (row, col, value) triplets; duplicates are summed, explicit
/// zeros kept so that the sparsity pattern does not depend on the values.
fn csc(m: usize, n: usize, mut t: Vec<(usize, usize, f64)>) -> CscMatrix<f64> {
    t.sort_by_key(|&(r, c, _)| (c, r));
    let mut colptr = vec![0usize; n + 1];
    let mut rowval = Vec::with_capacity(t.len());
    let mut nzval: Vec<f64> = Vec::with_capacity(t.len());
    let mut last: Option<(usize, usize)> = None;
    for (r, c, v) in t {
        if last == Some((r, c)) {
            *nzval.last_mut().expect("a previous entry") += v;
            continue;
        }
        rowval.push(r);
        nzval.push(v);
        colptr[c + 1] += 1;
        last = Some((r, c));
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

/// The stabilising solution of `P = Q + AᵀPA − AᵀPB (r I + BᵀPB)⁻¹ BᵀPA` by fixed-point
/// iteration from P = Q (symmetrised), or an error if it does not settle.
fn riccati(a: &[f64], b: &[f64], q_z: &[f64], r: f64, d: usize, q: usize) -> Result<Vec<f64>, MpcError> {
    let fail = Err(MpcError::InvalidConfig {
        field: "terminal",
        reason: "the Riccati iteration did not converge (is (A, B) stabilisable and r > 0?)",
    });
    if r <= 0.0 {
        return fail;
    }
    let mut p: Vec<f64> = (0..d * d).map(|k| 0.5 * (q_z[k] + q_z[(k % d) * d + k / d])).collect();
    let (mut pa, mut pb) = (vec![0.0; d * d], vec![0.0; d * q]);
    let (mut s, mut g) = (vec![0.0; q * q], vec![0.0; q * d]);
    for _ in 0..100_000 {
        // PA = P A, PB = P B.
        for i in 0..d {
            for j in 0..d {
                pa[i * d + j] = (0..d).map(|k| p[i * d + k] * a[k * d + j]).sum();
            }
            for j in 0..q {
                pb[i * q + j] = (0..d).map(|k| p[i * d + k] * b[k * q + j]).sum();
            }
        }
        // S = r I + Bᵀ P B, G = Bᵀ P A; solve S K = G for the gain K (q × d).
        for i in 0..q {
            for j in 0..q {
                s[i * q + j] =
                    (0..d).map(|k| b[k * q + i] * pb[k * q + j]).sum::<f64>() + if i == j { r } else { 0.0 };
            }
            for j in 0..d {
                g[i * d + j] = (0..d).map(|k| b[k * q + i] * pa[k * d + j]).sum();
            }
        }
        let k = solve(&mut s, &mut g, q, d).ok_or(MpcError::InvalidConfig {
            field: "terminal",
            reason: "singular r I + BᵀPB in the Riccati iteration",
        })?;
        // P' = Q + Aᵀ P A − Gᵀ K.
        let mut delta = 0.0f64;
        let mut scale = 0.0f64;
        let mut next = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..d {
                let apa: f64 = (0..d).map(|m| a[m * d + i] * pa[m * d + j]).sum();
                let gk: f64 = (0..q).map(|m| g[m * d + i] * k[m * d + j]).sum();
                next[i * d + j] = 0.5 * (q_z[i * d + j] + q_z[j * d + i]) + apa - gk;
            }
        }
        for i in 0..d {
            for j in 0..d {
                let v = 0.5 * (next[i * d + j] + next[j * d + i]);
                delta = delta.max((v - p[i * d + j]).abs());
                scale = scale.max(v.abs());
                p[i * d + j] = v;
            }
        }
        if !scale.is_finite() {
            return fail;
        }
        if delta <= 1e-12 * scale.max(1e-300) {
            return Ok(p);
        }
    }
    fail
}

/// Solves `S X = G` (S q × q, G q × d, both overwritten) by Gaussian elimination with partial
/// pivoting; returns X or None if S is singular.
fn solve(s: &mut [f64], g: &mut [f64], q: usize, d: usize) -> Option<Vec<f64>> {
    for c in 0..q {
        let piv = (c..q).max_by(|&x, &y| s[x * q + c].abs().total_cmp(&s[y * q + c].abs()))?;
        if s[piv * q + c].abs() < 1e-300 {
            return None;
        }
        for j in 0..q {
            s.swap(c * q + j, piv * q + j);
        }
        for j in 0..d {
            g.swap(c * d + j, piv * d + j);
        }
        for r in c + 1..q {
            let f = s[r * q + c] / s[c * q + c];
            for j in c..q {
                s[r * q + j] -= f * s[c * q + j];
            }
            for j in 0..d {
                g[r * d + j] -= f * g[c * d + j];
            }
        }
    }
    let mut x = vec![0.0; q * d];
    for c in (0..q).rev() {
        for j in 0..d {
            let tail: f64 = (c + 1..q).map(|m| s[c * q + m] * x[m * d + j]).sum();
            x[c * d + j] = (g[c * d + j] - tail) / s[c * q + c];
        }
    }
    Some(x)
}

impl Mpc {
    /// An MPC for the latent model `z' = A z + B u` (A d×d, B d×q, row-major) with state weight
    /// `q_z` (d×d, symmetric positive semi-definite) and target z* = 0 until [`Mpc::set_target`].
    /// (Over 80 lines on purpose: validation, then the sparse QP's blocks in the order
    /// the `QpLayout` lays them out, then the solver; splitting it would pass the same dozen
    /// arrays between pieces.)
    pub fn new(
        a: &[f64],
        b: &[f64],
        q_z: &[f64],
        d: usize,
        q: usize,
        cfg: MpcConfig,
    ) -> Result<Mpc, MpcError> {
        if d == 0 || q == 0 {
            return Err(MpcError::InvalidConfig { field: "d/q", reason: "dimensions must be >= 1" });
        }
        check_len("a", a, d * d)?;
        check_len("b", b, d * q)?;
        check_len("q_z", q_z, d * d)?;
        let bad = |field, reason| Err(MpcError::InvalidConfig { field, reason });
        if cfg.horizon == 0 {
            return bad("horizon", "must be >= 1");
        }
        if !(cfg.r.is_finite() && cfg.r >= 0.0) {
            return bad("r", "must be finite and >= 0");
        }
        if !(cfg.r_delta.is_finite() && cfg.r_delta >= 0.0) {
            return bad("r_delta", "must be finite and >= 0");
        }
        if cfg.u_max.is_nan() || cfg.u_max <= 0.0 {
            return bad("u_max", "must be > 0 (infinite for no bound)");
        }
        if !(cfg.tol_gap.is_finite() && cfg.tol_gap > 0.0) {
            return bad("tol_gap", "must be finite and > 0");
        }
        if cfg.max_iter == 0 {
            return bad("max_iter", "must be >= 1");
        }
        if let Some((lo, hi)) = &cfg.latent_box {
            if lo.len() != d || hi.len() != d {
                return Err(MpcError::Length {
                    what: "latent_box",
                    expected: d,
                    got: lo.len().min(hi.len()),
                });
            }
            if lo.iter().chain(hi).any(|v| v.is_nan()) {
                return bad("latent_box", "bounds must not be NaN");
            }
        }
        let n = cfg.horizon;
        let layout = QpLayout { d, q, n };
        let nv = layout.len();
        let (ui, zi) = (|t| layout.u(t), |t| layout.z(t));
        let q_n = match cfg.terminal {
            Terminal::Stage => q_z.to_vec(),
            Terminal::Riccati => riccati(a, b, q_z, cfg.r, d, q)?,
        };

        // Cost: upper triangle of P.
        let mut pt = Vec::new();
        for t in 1..=n {
            let w = if t == n { &q_n[..] } else { q_z };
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
        let settings: DefaultSettings<f64> = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .max_iter(cfg.max_iter)
            .tol_gap_abs(cfg.tol_gap)
            .tol_gap_rel(cfg.tol_gap)
            .iterative_refinement_enable(cfg.refine)
            .build()
            .map_err(|e| MpcError::Solver(e.to_string()))?;
        let q_vec = vec![0.0; nv];
        let solver = DefaultSolver::new(&p_mat, &q_vec, &a_mat, &b_vec, &cones, settings)
            .map_err(|e| MpcError::Solver(format!("{e:?}")))?;
        let fast = (cfg.fast_path && cfg.latent_box.is_none())
            .then(|| Condensed::new(a, b, q_z, &q_n, d, q, n, &cfg))
            .flatten();
        Ok(Mpc {
            d,
            q,
            n,
            cfg,
            a: a.to_vec(),
            b_mat: b.to_vec(),
            q_z: q_z.to_vec(),
            q_n,
            target: vec![0.0; d],
            q_vec,
            b_vec,
            solver,
            layout,
            failures: 0,
            fast,
            fast_steps: 0,
            fast_plan: None,
        })
    }

    /// An MPC on a model's latent dynamics steering towards the state `x_target`, with
    /// `Q_z = Jᵀ diag(q_x) J` (J the decoder's Jacobian at z* = Ψ(x_target), physical units).
    pub fn for_model(model: &Model, x_target: &[f32], q_x: &[f64], cfg: MpcConfig) -> Result<Mpc, MpcError> {
        let dims = model.dims();
        let (p, d, q) = (dims.p, dims.d, dims.q);
        check_len("q_x", q_x, p)?;
        let mut z_star = vec![0f32; d];
        model.encode(x_target, &mut z_star).map_err(MpcError::Model)?;
        let mut jac = vec![0f32; p * d];
        model.decoder_jacobian(&z_star, &mut jac).map_err(MpcError::Model)?;
        let q_z = weight_from_jacobian(&jac, q_x, p, d);
        let a: Vec<f64> = model.koopman_a().iter().map(|&v| f64::from(v)).collect();
        let b: Vec<f64> = model.koopman_b().iter().map(|&v| f64::from(v)).collect();
        let mut mpc = Mpc::new(&a, &b, &q_z, d, q, cfg)?;
        mpc.set_target(&z_star.iter().map(|&v| f64::from(v)).collect::<Vec<_>>())?;
        Ok(mpc)
    }

    /// The latent weight Q_z in use (d × d).
    pub fn weight(&self) -> &[f64] {
        &self.q_z
    }

    /// The latent target z*.
    pub fn target(&self) -> &[f64] {
        &self.target
    }

    /// Solves that ended in the fallback input.
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// Sets the latent target z*.
    pub fn set_target(&mut self, z_star: &[f64]) -> Result<(), MpcError> {
        check_len("z_star", z_star, self.d)?;
        self.target.copy_from_slice(z_star);
        if let Some(f) = &mut self.fast {
            f.set_target(z_star, self.d);
        }
        Ok(())
    }

    /// Steps the fast path served (no interior-point solve).
    pub fn fast_steps(&self) -> u64 {
        self.fast_steps
    }

    /// The unconstrained optimum if it meets the input bounds (then it is the QP's solution).
    fn try_fast(&mut self, z0: &[f64], u_prev: &[f64]) -> Option<MpcStep> {
        let fast = self.fast.as_ref()?;
        let (d, q, n) = (self.d, self.q, self.n);
        let (mut us, mut zs) = self.fast_plan.take().unwrap_or_default();
        fast.inputs(z0, u_prev, &mut us);
        let u_max = self.cfg.u_max;
        if !us.iter().all(|u| u.is_finite() && u.abs() <= u_max) {
            self.fast_plan = None;
            return None;
        }
        // The latent plan, z_{t+1} = A z_t + B u_t.
        zs.clear();
        let mut z = z0.to_vec();
        let mut next = vec![0.0; d];
        for t in 0..n {
            for i in 0..d {
                next[i] = (0..d).map(|j| self.a[i * d + j] * z[j]).sum::<f64>()
                    + (0..q).map(|k| self.b_mat[i * q + k] * us[t * q + k]).sum::<f64>();
            }
            zs.extend_from_slice(&next);
            core::mem::swap(&mut z, &mut next);
        }
        let u = us[..q].to_vec();
        self.fast_plan = Some((us, zs));
        self.fast_steps += 1;
        Some(MpcStep { u, status: MpcStatus::Solved, iterations: 0 })
    }

    /// One control step from the latent estimate `z0`, `u_prev` being the input applied last
    /// (used by the rate penalty and as the fallback).
    pub fn step(&mut self, z0: &[f64], u_prev: &[f64]) -> Result<MpcStep, MpcError> {
        let (d, q, n) = (self.d, self.q, self.n);
        check_len("z0", z0, d)?;
        check_len("u_prev", u_prev, q)?;
        if let Some(step) = self.try_fast(z0, u_prev) {
            return Ok(step);
        }
        // Linear cost: −(W + Wᵀ) z* on every z_t (W = Q_z, the terminal weight at t = N),
        // −2 r_Δ u_prev on u_0.
        for i in 0..d {
            let lin =
                |w: &[f64]| -(0..d).map(|j| (w[i * d + j] + w[j * d + i]) * self.target[j]).sum::<f64>();
            let (stage, last) = (lin(&self.q_z), lin(&self.q_n));
            for t in 1..=n {
                self.q_vec[self.layout.z(t) + i] = if t == n { last } else { stage };
            }
        }
        for k in 0..q {
            self.q_vec[k] = -2.0 * self.cfg.r_delta * u_prev[k];
        }
        // Initial-state rows: z_1 − B u_0 = A z0.
        for i in 0..d {
            self.b_vec[i] = (0..d).map(|j| self.a[i * d + j] * z0[j]).sum();
        }
        self.solver.update_q(&self.q_vec).map_err(|e| MpcError::Solver(e.to_string()))?;
        self.solver.update_b(&self.b_vec).map_err(|e| MpcError::Solver(e.to_string()))?;
        self.solver.solve();
        let sol = &self.solver.solution;
        let status = match sol.status {
            SolverStatus::Solved => MpcStatus::Solved,
            SolverStatus::AlmostSolved => MpcStatus::AlmostSolved,
            SolverStatus::MaxIterations | SolverStatus::MaxTime => MpcStatus::MaxIterations,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => MpcStatus::Infeasible,
            _ => MpcStatus::NumericalError,
        };
        let u = if status.is_ok() && sol.x[..q].iter().all(|v| v.is_finite()) {
            sol.x[..q].iter().map(|v| v.clamp(-self.cfg.u_max, self.cfg.u_max)).collect()
        } else {
            self.failures += 1;
            let held = match self.cfg.fallback {
                Fallback::Hold => u_prev.to_vec(),
                Fallback::Zero => vec![0.0; q],
            };
            held.into_iter().map(|v| v.clamp(-self.cfg.u_max, self.cfg.u_max)).collect()
        };
        Ok(MpcStep { u, status, iterations: sol.iterations })
    }

    /// The weight on the last predicted state (Q_z, or the Riccati solution).
    pub fn terminal_weight(&self) -> &[f64] {
        &self.q_n
    }

    /// The whole optimal input sequence of the last solve (N × q), if it succeeded.
    pub fn planned_inputs(&self) -> Option<Vec<f64>> {
        if let Some((us, _)) = &self.fast_plan {
            return Some(us.clone());
        }
        let sol = &self.solver.solution;
        if !matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return None;
        }
        let q = self.q;
        let l = self.layout;
        Some((0..self.n).flat_map(|t| sol.x[l.u(t)..l.u(t) + q].iter().copied()).collect())
    }

    /// The predicted latent trajectory of the last solve (N × d), if it succeeded.
    pub fn planned_latents(&self) -> Option<Vec<f64>> {
        if let Some((_, zs)) = &self.fast_plan {
            return Some(zs.clone());
        }
        let sol = &self.solver.solution;
        if !matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return None;
        }
        let d = self.d;
        let l = self.layout;
        Some((1..=self.n).flat_map(|t| sol.x[l.z(t)..l.z(t) + d].iter().copied()).collect())
    }
}

/// `Jᵀ diag(q_x) J` for a p × d Jacobian (row-major f32), as d × d f64.
pub fn weight_from_jacobian(jac: &[f32], q_x: &[f64], p: usize, d: usize) -> Vec<f64> {
    let mut w = vec![0.0; d * d];
    for i in 0..d {
        for j in 0..d {
            w[i * d + j] =
                (0..p).map(|k| f64::from(jac[k * d + i]) * q_x[k] * f64::from(jac[k * d + j])).sum();
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    type Mat = Vec<Vec<f64>>;

    fn mat(v: &[f64], r: usize, c: usize) -> Mat {
        (0..r).map(|i| v[i * c..(i + 1) * c].to_vec()).collect()
    }
    fn mul(a: &Mat, b: &Mat) -> Mat {
        let (n, k, m) = (a.len(), b.len(), b[0].len());
        (0..n).map(|i| (0..m).map(|j| (0..k).map(|l| a[i][l] * b[l][j]).sum()).collect()).collect()
    }
    fn tr(a: &Mat) -> Mat {
        (0..a[0].len()).map(|j| (0..a.len()).map(|i| a[i][j]).collect()).collect()
    }
    fn sub(a: &Mat, b: &Mat) -> Mat {
        a.iter().zip(b).map(|(x, y)| x.iter().zip(y).map(|(p, q)| p - q).collect()).collect()
    }
    fn add(a: &Mat, b: &Mat) -> Mat {
        a.iter().zip(b).map(|(x, y)| x.iter().zip(y).map(|(p, q)| p + q).collect()).collect()
    }

    /// Finite-horizon LQR by the backward Riccati recursion (q = 1), rolled forward from z0.
    fn riccati_inputs(a: &[f64], b: &[f64], qz: &[f64], r: f64, d: usize, n: usize, z0: &[f64]) -> Vec<f64> {
        let (am, bm, qm) = (mat(a, d, d), mat(b, d, 1), mat(qz, d, d));
        let mut p = qm.clone();
        let mut gains = vec![];
        for _ in 0..n {
            let pb = mul(&p, &bm);
            let s = r + mul(&tr(&bm), &pb)[0][0];
            let k: Mat =
                mul(&tr(&pb), &am).into_iter().map(|row| row.into_iter().map(|v| v / s).collect()).collect();
            let next = add(&qm, &mul(&mul(&tr(&am), &p), &sub(&am, &mul(&bm, &k))));
            gains.push(k);
            p = next;
        }
        gains.reverse();
        let mut z: Mat = z0.iter().map(|&v| vec![v]).collect();
        let mut us = vec![];
        for k in &gains {
            let u = -mul(k, &z)[0][0];
            us.push(u);
            z = add(&mul(&am, &z), &mul(&bm, &vec![vec![u]]));
        }
        us
    }

    #[test]
    fn unconstrained_solution_is_the_finite_horizon_lqr() {
        let b = [0.5, -0.3, 1.0];
        let qz = [2.0, 0.3, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 0.5];
        for (a, refine) in [
            ([0.9, 0.1, 0.0, 0.0, 0.8, 0.2, 0.1, 0.0, 0.7], false), // stable
            ([1.2, 0.1, 0.0, 0.0, 1.05, 0.3, 0.2, 0.0, 0.9], false), // unstable
            ([1.2, 0.1, 0.0, 0.0, 1.05, 0.3, 0.2, 0.0, 0.9], true),
        ] {
            let cfg = MpcConfig { horizon: 12, r: 0.1, tol_gap: 1e-12, refine, ..Default::default() };
            let mut mpc = Mpc::new(&a, &b, &qz, 3, 1, cfg).unwrap();
            let z0 = [1.0, -0.5, 0.3];
            let step = mpc.step(&z0, &[0.0]).unwrap();
            assert_eq!(step.status, MpcStatus::Solved);
            let plan = mpc.planned_inputs().unwrap();
            let reference = riccati_inputs(&a, &b, &qz, 0.1, 3, 12, &z0);
            for (t, (u, v)) in plan.iter().zip(&reference).enumerate() {
                assert!((u - v).abs() < 1e-6, "a = {a:?}, t = {t}: {u} vs {v}");
            }
            assert!((step.u[0] - reference[0]).abs() < 1e-6);
        }
    }

    #[test]
    fn riccati_terminal_makes_every_horizon_the_infinite_horizon_lqr() {
        let b = [0.5, -0.3, 1.0];
        let qz = [2.0, 0.3, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 0.5];
        let a = [1.2, 0.1, 0.0, 0.0, 1.05, 0.3, 0.2, 0.0, 0.9]; // unstable
        let z0 = [1.0, -0.5, 0.3];
        // A long finite horizon converges to the stationary gain (100 steps: the helper's
        // unsymmetrised recursion drifts to the anti-stabilising solution after ~150).
        let stationary = riccati_inputs(&a, &b, &qz, 0.1, 3, 100, &z0)[0];
        for horizon in [1, 3, 12] {
            let cfg = MpcConfig {
                horizon,
                r: 0.1,
                tol_gap: 1e-12,
                terminal: Terminal::Riccati,
                ..Default::default()
            };
            let mut mpc = Mpc::new(&a, &b, &qz, 3, 1, cfg).unwrap();
            let u = mpc.step(&z0, &[0.0]).unwrap().u[0];
            assert!((u - stationary).abs() < 1e-6, "N = {horizon}: {u} vs {stationary}");
            // Without the terminal weight a short horizon gives another input.
            if horizon == 1 {
                let cfg = MpcConfig { horizon, r: 0.1, tol_gap: 1e-12, ..Default::default() };
                let u1 = Mpc::new(&a, &b, &qz, 3, 1, cfg).unwrap().step(&z0, &[0.0]).unwrap().u[0];
                assert!((u1 - stationary).abs() > 1e-3, "{u1} vs {stationary}");
            }
        }
        // An unstabilisable pair is an error naming the setting.
        let cfg = MpcConfig { terminal: Terminal::Riccati, ..Default::default() };
        let e = Mpc::new(&[2.0, 0.0, 0.0, 0.5], &[0.0, 1.0], &[1.0, 0.0, 0.0, 1.0], 2, 1, cfg).err().unwrap();
        assert!(e.to_string().contains("terminal"), "{e}");
    }

    #[test]
    fn input_bounds_hold_and_bind() {
        let a = [1.1, 0.2, 0.0, 0.95];
        let b = [0.0, 1.0];
        let cfg = MpcConfig { horizon: 15, u_max: 0.5, ..Default::default() };
        let mut mpc = Mpc::new(&a, &b, &[1.0, 0.0, 0.0, 1.0], 2, 1, cfg).unwrap();
        let step = mpc.step(&[3.0, -2.0], &[0.0]).unwrap();
        assert!(step.status.is_ok());
        let plan = mpc.planned_inputs().unwrap();
        assert!(plan.iter().all(|u| u.abs() <= 0.5 + 1e-7), "{plan:?}");
        assert!(plan.iter().any(|u| u.abs() > 0.5 - 1e-4), "the bound should be active: {plan:?}");
    }

    #[test]
    fn infeasible_latent_box_gives_the_status_and_the_fallback() {
        let a = [0.9, 0.0, 0.0, 0.9];
        let b = [0.1, 0.1];
        let cfg = MpcConfig {
            horizon: 10,
            u_max: 1.0,
            latent_box: Some((vec![5.0, 5.0], vec![6.0, 6.0])),
            ..Default::default()
        };
        let mut mpc = Mpc::new(&a, &b, &[1.0, 0.0, 0.0, 1.0], 2, 1, cfg).unwrap();
        let step = mpc.step(&[0.0, 0.0], &[0.7]).unwrap();
        assert_eq!(step.status, MpcStatus::Infeasible);
        assert_eq!(step.u, vec![0.7], "the held input");
        assert_eq!(mpc.failures(), 1);
        assert!(mpc.planned_inputs().is_none());
    }

    #[test]
    fn target_rate_penalty_and_data_updates() {
        // A pure integrator reaches a target; the rate penalty smooths the inputs.
        let cfg = |r_delta| MpcConfig { horizon: 20, r: 1e-3, r_delta, u_max: 2.0, ..Default::default() };
        let mut rough = Mpc::new(&[1.0], &[1.0], &[1.0], 1, 1, cfg(0.0)).unwrap();
        let mut smooth = Mpc::new(&[1.0], &[1.0], &[1.0], 1, 1, cfg(5.0)).unwrap();
        for m in [&mut rough, &mut smooth] {
            m.set_target(&[3.0]).unwrap();
            m.step(&[0.0], &[0.0]).unwrap();
        }
        let lat = rough.planned_latents().unwrap();
        assert!((lat[19] - 3.0).abs() < 1e-3, "{lat:?}");
        let jumps = |m: &Mpc| {
            let u = m.planned_inputs().unwrap();
            u.windows(2).map(|w| (w[1] - w[0]).abs()).fold(u[0].abs(), f64::max)
        };
        assert!(jumps(&smooth) < 0.5 * jumps(&rough), "{} vs {}", jumps(&smooth), jumps(&rough));
        // A second step from another state reuses the solver and gives that state's answer.
        let u1 = rough.step(&[2.0], &[0.0]).unwrap().u[0];
        assert!((u1 - 1.0).abs() < 1e-3, "one step to the target: {u1}");
    }

    #[test]
    fn the_fast_path_is_the_qp_solution_when_the_bounds_are_inactive_and_defers_when_they_bind() {
        // A 3-state unstable model with a rate penalty and a target; states from a fixed LCG.
        let a = [1.2, 0.1, 0.0, 0.0, 1.05, 0.3, 0.2, 0.0, 0.9];
        let b = [0.5, -0.3, 1.0];
        let qz = [2.0, 0.3, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 0.5];
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for (terminal, r_delta) in [(Terminal::Stage, 0.0), (Terminal::Riccati, 0.05)] {
            let cfg = MpcConfig {
                horizon: 20,
                r: 0.05,
                r_delta,
                u_max: 1.0,
                tol_gap: 1e-10,
                terminal,
                ..Default::default()
            };
            let mut fast = Mpc::new(&a, &b, &qz, 3, 1, cfg.clone()).unwrap();
            let mut qp = Mpc::new(&a, &b, &qz, 3, 1, MpcConfig { fast_path: false, ..cfg }).unwrap();
            for m in [&mut fast, &mut qp] {
                m.set_target(&[0.2, -0.1, 0.05]).unwrap();
            }
            let mut served = 0;
            for k in 0..200 {
                let scale = if k % 2 == 0 { 0.05 } else { 2.0 }; // bounds inactive, then active
                let z0 = [scale * next(), scale * next(), scale * next()];
                let u_prev = [0.3 * next()];
                let before = fast.fast_steps();
                let (f, s) = (fast.step(&z0, &u_prev).unwrap(), qp.step(&z0, &u_prev).unwrap());
                assert!(f.status.is_ok() && s.status.is_ok());
                assert!((f.u[0] - s.u[0]).abs() < 1e-6, "k = {k}: {} vs {}", f.u[0], s.u[0]);
                let (pf, ps) = (fast.planned_inputs().unwrap(), qp.planned_inputs().unwrap());
                assert!(pf.iter().zip(&ps).all(|(x, y)| (x - y).abs() < 1e-6), "k = {k}");
                let (lf, ls) = (fast.planned_latents().unwrap(), qp.planned_latents().unwrap());
                assert!(lf.iter().zip(&ls).all(|(x, y)| (x - y).abs() < 1e-5), "k = {k}");
                served += fast.fast_steps() - before;
            }
            assert_eq!(qp.fast_steps(), 0);
            assert!((60..200).contains(&served), "fast path served {served} of 200");
        }
    }

    #[test]
    fn bad_setups_are_errors() {
        let ok = MpcConfig::default();
        assert!(matches!(
            Mpc::new(&[1.0; 3], &[1.0], &[1.0], 1, 1, ok.clone()),
            Err(MpcError::Length { what: "a", .. })
        ));
        assert!(matches!(
            Mpc::new(&[f64::NAN], &[1.0], &[1.0], 1, 1, ok.clone()),
            Err(MpcError::NonFinite { what: "a", index: 0 })
        ));
        let bad = MpcConfig { horizon: 0, ..ok.clone() };
        assert!(matches!(
            Mpc::new(&[1.0], &[1.0], &[1.0], 1, 1, bad),
            Err(MpcError::InvalidConfig { field: "horizon", .. })
        ));
        let bad = MpcConfig { u_max: -1.0, ..ok.clone() };
        assert!(Mpc::new(&[1.0], &[1.0], &[1.0], 1, 1, bad).is_err());
        let mut m = Mpc::new(&[1.0], &[1.0], &[1.0], 1, 1, ok).unwrap();
        assert!(matches!(m.step(&[f64::INFINITY], &[0.0]), Err(MpcError::NonFinite { what: "z0", .. })));
        assert!(m.set_target(&[1.0, 2.0]).is_err());
    }
}
