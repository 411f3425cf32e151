//! Latent model-predictive control on Clarabel (docs/control.md). Horizon N:
//!
//! ```text
//! minimise  Σ_{t=1..N} (z_t − z*)ᵀ Q_z (z_t − z*) + Σ_{t=0..N−1} r ‖u_t‖² + r_Δ ‖u_t − u_{t−1}‖²
//! s.t.      z_{t+1} = A z_t + B u_t,  z_0 given,  |u_t| ≤ u_max,  z_lo ≤ z_t ≤ z_hi (optional)
//! ```
//!
//! Two forms of the same QP ([`QpForm`]): condensed over the inputs alone, pre-stabilised by
//! the model's own LQR gain (the default, `condensed.rs`), or sparse over inputs and latents
//! with the dynamics as equality rows (`sparse.rs`). Either is built once; each step rewrites
//! only the vectors `q` and `b` in place. Clarabel is an interior-point solver and takes no
//! primal–dual warm start: what carries over between steps is the solver itself, with its
//! equilibration, KKT structure and symbolic factorisation. Before any solve, the exact fast
//! path: when the unconstrained optimum meets the input bounds it is the QP's solution, and
//! when it does not, a dual active-set method on the input bounds (Goldfarb–Idnani) finds the
//! QP's solution and certifies it by the optimality conditions; Clarabel solves what that
//! leaves (a latent box, a numerically stuck step). A failed solve applies the configured
//! fallback (by default the previous input).

mod condensed;
mod linalg;
mod sparse;

use clarabel::solver::SolverStatus;

use crate::model::Model;
use condensed::{ActiveSetScratch, CondensedQp, FastPath, Prediction, Shortcut};
use linalg::{lqr_gain, riccati};
use sparse::SparseQp;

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

/// Which form of the QP the interior-point solver gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum QpForm {
    /// Inputs and latents with the dynamics as equality rows: a banded KKT system (default:
    /// measured faster at N = 20 and 50, benches/README.md).
    #[default]
    Sparse,
    /// Inputs only (N·q variables), pre-stabilised by the model's LQR gain; the constraints are
    /// dense rows in the inputs.
    Condensed,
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
    /// condensed form, satisfies the input bounds, or the dual active-set method below certifies a
    /// solution, it is the QP's solution and no interior-point solve runs. Off when a latent
    /// box is set.
    pub fast_path: bool,
    /// Steps per input the fast path's dual active-set method may take when the unconstrained
    /// optimum leaves the input bounds (default 4; 0: only the unconstrained optimum is tried).
    /// The method (Goldfarb–Idnani) holds inputs at their bounds one at a time and ends, in
    /// finitely many steps, at the QP's solution, which it certifies by the optimality
    /// conditions; the budget only stops a numerically stuck one, which then goes to Clarabel.
    pub active_set_budget: usize,
    /// The QP's form (default [`QpForm::Sparse`]).
    pub form: QpForm,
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
            active_set_budget: 4,
            form: QpForm::Sparse,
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

/// How one control step of [`Mpc::step_into`] ended (its input is in the caller's buffer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MpcOutcome {
    /// How the solve ended.
    pub status: MpcStatus,
    /// Interior-point iterations taken (0 on the fast path).
    pub iterations: u32,
}

/// The QP a step falls back to when the fast path declines.
enum Qp {
    Sparse(Box<SparseQp>),
    Condensed(Box<CondensedQp>),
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
    qp: Qp,
    failures: u64,
    fast: Option<FastPath>,
    fast_steps: u64,
    active_set_steps: u64,
    /// The model's infinite-horizon LQR gain (q × d, u = −K z), when it exists.
    lqr_gain: Option<Vec<f64>>,
    /// The last successful solve's plan.
    plan: Option<Plan>,
    /// The fast path's work vectors, kept between steps.
    scratch: FastScratch,
}

/// The fast path's work vectors: the dual active-set method's.
#[derive(Debug, Clone, Default)]
struct FastScratch {
    active_set: ActiveSetScratch,
}

/// A solve's plan: its inputs and how to get its latents.
#[derive(Debug, Clone, Default)]
struct Plan {
    /// Inputs, N × q.
    us: Vec<f64>,
    /// Latents, N × d, as the QP gave them (unused while `rolled` holds).
    zs: Vec<f64>,
    /// The latent the plan starts from (the fast path's).
    z0: Vec<f64>,
    /// Whether the latents are `z0` rolled out under `us` on request (the fast path's plan:
    /// a step computes none).
    rolled: bool,
}

impl core::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Mpc")
            .field("d", &self.d)
            .field("q", &self.q)
            .field("horizon", &self.n)
            .field("form", &self.cfg.form)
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

/// Checks the settings against the problem's dimensions.
fn validate(cfg: &MpcConfig, d: usize) -> Result<(), MpcError> {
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
            return Err(MpcError::Length { what: "latent_box", expected: d, got: lo.len().min(hi.len()) });
        }
        if lo.iter().chain(hi).any(|v| v.is_nan()) {
            return bad("latent_box", "bounds must not be NaN");
        }
    }
    Ok(())
}

impl Mpc {
    /// An MPC for the latent model `z' = A z + B u` (A d×d, B d×q, row-major) with state weight
    /// `q_z` (d×d, symmetric positive semi-definite) and target z* = 0 until [`Mpc::set_target`].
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
        validate(&cfg, d)?;
        // The model's own infinite-horizon LQR: the Riccati terminal weight, and the gain that
        // pre-stabilises the condensed form (zero when it does not exist, e.g. r = 0).
        let lqr = riccati(a, b, q_z, cfg.r, d, q);
        let q_n = match (cfg.terminal, &lqr) {
            (Terminal::Stage, _) => q_z.to_vec(),
            (Terminal::Riccati, Ok(p)) => p.clone(),
            (Terminal::Riccati, Err(e)) => return Err(e.clone()),
        };
        let gain = lqr
            .ok()
            .and_then(|p| lqr_gain(a, b, &p, cfg.r, d, q))
            .filter(|k| k.iter().all(|v| v.is_finite()));
        let lqr_gain = gain.clone();
        let gain = gain.unwrap_or_else(|| vec![0.0; q * d]);
        let settings = CondensedQp::settings(&cfg)?;
        let want_fast = cfg.fast_path && cfg.latent_box.is_none();
        let pred = (want_fast || cfg.form == QpForm::Condensed)
            .then(|| Prediction::new(a, b, &gain, q_z, &q_n, d, q, &cfg));
        let fast = if want_fast { pred.as_ref().and_then(FastPath::new) } else { None };
        let qp = match (cfg.form, pred) {
            (QpForm::Condensed, Some(pred)) => {
                Qp::Condensed(Box::new(CondensedQp::new(pred, &cfg, settings)?))
            }
            _ => Qp::Sparse(Box::new(SparseQp::new(a, b, q_z, &q_n, d, q, &cfg, settings)?)),
        };
        Ok(Mpc {
            d,
            q,
            n: cfg.horizon,
            cfg,
            a: a.to_vec(),
            b_mat: b.to_vec(),
            q_z: q_z.to_vec(),
            q_n,
            target: vec![0.0; d],
            qp,
            failures: 0,
            fast,
            fast_steps: 0,
            active_set_steps: 0,
            lqr_gain,
            plan: None,
            scratch: FastScratch::default(),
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

    /// The settings this controller was built with.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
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
            f.set_target(z_star);
        }
        Ok(())
    }

    /// Steps the fast path served (no interior-point solve).
    pub fn fast_steps(&self) -> u64 {
        self.fast_steps
    }

    /// The model's own infinite-horizon LQR gain for Q_z and r (q × d, row-major; the law
    /// `u = −K z`), which the unconstrained MPC with the Riccati terminal weight applies; None
    /// when the Riccati iteration does not settle.
    pub fn lqr_gain(&self) -> Option<&[f64]> {
        self.lqr_gain.as_deref()
    }

    /// Of the fast steps, those certified with some inputs on their bounds.
    pub fn active_set_steps(&self) -> u64 {
        self.active_set_steps
    }

    /// The QP form in use (the sparse one when the condensed form could not be built).
    pub fn form(&self) -> QpForm {
        match self.qp {
            Qp::Sparse(_) => QpForm::Sparse,
            Qp::Condensed(_) => QpForm::Condensed,
        }
    }

    /// The unconstrained optimum if it meets the input bounds (then it is the QP's solution):
    /// its first input written into `u`, true; false (and `u` untouched) when it does not
    /// apply.
    fn try_fast(&mut self, z0: &[f64], u_prev: &[f64], u: &mut [f64]) -> bool {
        let Some(fast) = self.fast.as_ref() else { return false };
        let mut plan = self.plan.take().unwrap_or_default();
        let us = &mut plan.us;
        fast.inputs(z0, u_prev, us);
        let shortcut = if us.iter().all(|u| u.is_finite()) {
            fast.solve_box(us, self.cfg.u_max, self.cfg.active_set_budget, &mut self.scratch.active_set)
        } else {
            None
        };
        let Some(shortcut) = shortcut else {
            self.plan = Some(plan);
            return false;
        };
        if shortcut == Shortcut::ActiveSet {
            self.active_set_steps += 1;
        }
        u.copy_from_slice(&us[..self.q]);
        plan.z0.clear();
        plan.z0.extend_from_slice(z0);
        plan.rolled = true;
        self.plan = Some(plan);
        self.fast_steps += 1;
        true
    }

    /// One control step from the latent estimate `z0`, `u_prev` being the input applied last
    /// (used by the rate penalty and as the fallback).
    pub fn step(&mut self, z0: &[f64], u_prev: &[f64]) -> Result<MpcStep, MpcError> {
        let mut u = vec![0.0; self.q];
        let MpcOutcome { status, iterations } = self.step_into(z0, u_prev, &mut u)?;
        Ok(MpcStep { u, status, iterations })
    }

    /// [`Mpc::step`] writing the input to apply now into `u` (q values): a step the fast path
    /// serves allocates nothing.
    pub fn step_into(&mut self, z0: &[f64], u_prev: &[f64], u: &mut [f64]) -> Result<MpcOutcome, MpcError> {
        let q = self.q;
        check_len("z0", z0, self.d)?;
        check_len("u_prev", u_prev, q)?;
        if u.len() != q {
            // The caller's buffer: its length matters, not what it holds.
            return Err(MpcError::Length { what: "u", expected: q, got: u.len() });
        }
        if self.try_fast(z0, u_prev, u) {
            return Ok(MpcOutcome { status: MpcStatus::Solved, iterations: 0 });
        }
        let Plan { mut us, mut zs, z0: start, .. } = self.plan.take().unwrap_or_default();
        let (status, iterations) = match &mut self.qp {
            Qp::Sparse(qp) => qp.solve(z0, u_prev, &self.target, self.cfg.r_delta, &mut us, &mut zs)?,
            Qp::Condensed(qp) => qp.solve(z0, u_prev, &self.target, &mut us, &mut zs)?,
        };
        let status = match status {
            SolverStatus::Solved => MpcStatus::Solved,
            SolverStatus::AlmostSolved => MpcStatus::AlmostSolved,
            SolverStatus::MaxIterations | SolverStatus::MaxTime => MpcStatus::MaxIterations,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => MpcStatus::Infeasible,
            _ => MpcStatus::NumericalError,
        };
        let u_max = self.cfg.u_max;
        if status.is_ok() && us.len() >= q && us[..q].iter().all(|v| v.is_finite()) {
            u.iter_mut().zip(&us[..q]).for_each(|(u, v)| *u = v.clamp(-u_max, u_max));
            self.plan = Some(Plan { us, zs, z0: start, rolled: false });
        } else {
            self.failures += 1;
            match self.cfg.fallback {
                Fallback::Hold => u.iter_mut().zip(u_prev).for_each(|(u, v)| *u = v.clamp(-u_max, u_max)),
                Fallback::Zero => u.fill(0.0),
            }
        }
        Ok(MpcOutcome { status, iterations })
    }

    /// The weight on the last predicted state (Q_z, or the Riccati solution).
    pub fn terminal_weight(&self) -> &[f64] {
        &self.q_n
    }

    /// The whole optimal input sequence of the last step (N × q), if it succeeded.
    pub fn planned_inputs(&self) -> Option<&[f64]> {
        self.plan.as_ref().map(|p| p.us.as_slice())
    }

    /// The predicted latent trajectory of the last step (N × d), if it succeeded.
    pub fn planned_latents(&self) -> Option<Vec<f64>> {
        let p = self.plan.as_ref()?;
        Some(if p.rolled { self.roll_out(&p.z0, &p.us) } else { p.zs.clone() })
    }

    /// The latents `z_{t+1} = A z_t + B u_t` from `z0` under `us` (N × d).
    fn roll_out(&self, z0: &[f64], us: &[f64]) -> Vec<f64> {
        let (d, q) = (self.d, self.q);
        let mut zs = Vec::with_capacity(self.n * d);
        let (mut z, mut next) = (z0.to_vec(), vec![0.0; d]);
        for t in 0..self.n {
            for i in 0..d {
                next[i] = (0..d).map(|j| self.a[i * d + j] * z[j]).sum::<f64>()
                    + (0..q).map(|k| self.b_mat[i * q + k] * us[t * q + k]).sum::<f64>();
            }
            zs.extend_from_slice(&next);
            core::mem::swap(&mut z, &mut next);
        }
        zs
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
            // The fast path, and each form's interior-point solve alone.
            for (fast_path, form) in
                [(true, QpForm::Condensed), (false, QpForm::Condensed), (false, QpForm::Sparse)]
            {
                let cfg = MpcConfig {
                    horizon: 12,
                    r: 0.1,
                    tol_gap: 1e-12,
                    refine,
                    fast_path,
                    form,
                    ..Default::default()
                };
                let mut mpc = Mpc::new(&a, &b, &qz, 3, 1, cfg).unwrap();
                assert_eq!(mpc.form(), form);
                let z0 = [1.0, -0.5, 0.3];
                let step = mpc.step(&z0, &[0.0]).unwrap();
                assert_eq!(step.status, MpcStatus::Solved);
                assert_eq!(mpc.fast_steps(), u64::from(fast_path));
                let plan = mpc.planned_inputs().unwrap();
                let reference = riccati_inputs(&a, &b, &qz, 0.1, 3, 12, &z0);
                for (t, (u, v)) in plan.iter().zip(&reference).enumerate() {
                    assert!((u - v).abs() < 1e-6, "a = {a:?}, {form:?}, t = {t}: {u} vs {v}");
                }
                assert!((step.u[0] - reference[0]).abs() < 1e-6);
            }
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

    /// `step_into` is `step` into the caller's buffer: the same bits and status on the fast
    /// path, the QP and the fallback, and a buffer of the wrong length is an error naming it.
    #[test]
    fn step_into_gives_what_step_gives() {
        let a = [1.1, 0.2, 0.0, 0.95];
        let b = [0.0, 1.0];
        let infeasible = Some((vec![5.0, 5.0], vec![6.0, 6.0]));
        for (fast_path, latent_box) in [(true, None), (false, None), (true, infeasible)] {
            let cfg = MpcConfig { horizon: 15, u_max: 0.5, fast_path, latent_box, ..Default::default() };
            let mut one = Mpc::new(&a, &b, &[1.0, 0.0, 0.0, 1.0], 2, 1, cfg.clone()).unwrap();
            let mut two = Mpc::new(&a, &b, &[1.0, 0.0, 0.0, 1.0], 2, 1, cfg).unwrap();
            // Small states (bounds inactive) and large ones (bounds active).
            for z in [[0.01, -0.02], [0.3, 0.1], [3.0, -2.0], [-4.0, 1.0]] {
                let s = one.step(&z, &[0.2]).unwrap();
                let mut u = [f64::NAN];
                let o = two.step_into(&z, &[0.2], &mut u).unwrap();
                assert_eq!((o.status, o.iterations), (s.status, s.iterations), "{z:?}");
                assert_eq!(u[0].to_bits(), s.u[0].to_bits(), "{z:?}");
                assert_eq!(one.planned_inputs(), two.planned_inputs());
            }
            assert_eq!((one.fast_steps(), one.failures()), (two.fast_steps(), two.failures()));
        }
        let mut mpc = Mpc::new(&a, &b, &[1.0, 0.0, 0.0, 1.0], 2, 1, MpcConfig::default()).unwrap();
        let e = mpc.step_into(&[0.0, 0.0], &[0.0], &mut [0.0; 2]).unwrap_err();
        assert!(matches!(e, MpcError::Length { what: "u", expected: 1, got: 2 }), "{e:?}");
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
        for (terminal, r_delta) in [(Terminal::Stage, 0.0), (Terminal::Riccati, 0.05)] {
            // The unconstrained optimum alone, then with the dual active-set method.
            let mut served_by = vec![];
            for budget in [0, 4] {
                let mut seed = 12345u64;
                let mut next = || {
                    seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
                };
                let cfg = MpcConfig {
                    horizon: 20,
                    r: 0.05,
                    r_delta,
                    u_max: 1.0,
                    tol_gap: 1e-10,
                    terminal,
                    active_set_budget: budget,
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
                    assert!(pf.iter().zip(ps).all(|(x, y)| (x - y).abs() < 1e-6), "k = {k}");
                    let (lf, ls) = (fast.planned_latents().unwrap(), qp.planned_latents().unwrap());
                    assert!(lf.iter().zip(&ls).all(|(x, y)| (x - y).abs() < 1e-5), "k = {k}");
                    served += fast.fast_steps() - before;
                }
                assert_eq!(qp.fast_steps(), 0);
                assert_eq!(fast.active_set_steps() > 0, budget > 0);
                served_by.push(served);
            }
            let [plain, searched] = served_by[..] else { unreachable!() };
            assert!((60..200).contains(&plain), "the unconstrained optimum served {plain} of 200");
            assert_eq!(searched, 200, "the dual active-set method served {searched} of 200 (plain {plain})");
        }
    }

    #[test]
    fn condensed_and_sparse_forms_agree_with_bounds_active_and_inactive() {
        // An unstable 3-state model (its 50th power is ~1e4), the QP alone in both forms.
        let a = [1.2, 0.1, 0.0, 0.0, 1.05, 0.3, 0.2, 0.0, 0.9];
        let b = [0.5, -0.3, 1.0];
        let qz = [2.0, 0.3, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 0.5];
        let mut seed = 777u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let cases = [
            (Terminal::Stage, 0.0, 20, None),
            (Terminal::Riccati, 0.05, 20, None),
            (Terminal::Riccati, 0.0, 50, None),
            (Terminal::Riccati, 0.0, 10, Some((vec![-3.0, -3.0, -3.0], vec![3.0, 3.0, 3.0]))),
        ];
        for (terminal, r_delta, horizon, latent_box) in cases {
            let cfg = MpcConfig {
                horizon,
                r: 0.05,
                r_delta,
                u_max: 1.0,
                tol_gap: 1e-10,
                terminal,
                latent_box,
                fast_path: false,
                ..Default::default()
            };
            let mut dense =
                Mpc::new(&a, &b, &qz, 3, 1, MpcConfig { form: QpForm::Condensed, ..cfg.clone() }).unwrap();
            let mut sparse = Mpc::new(&a, &b, &qz, 3, 1, MpcConfig { form: QpForm::Sparse, ..cfg }).unwrap();
            for m in [&mut dense, &mut sparse] {
                m.set_target(&[0.2, -0.1, 0.05]).unwrap();
            }
            let (mut active, mut infeasible) = (0, 0);
            for k in 0..100 {
                let scale = if k % 2 == 0 { 0.05 } else { 1.5 };
                let z0 = [scale * next(), scale * next(), scale * next()];
                let u_prev = [0.3 * next()];
                let (c, s) = (dense.step(&z0, &u_prev).unwrap(), sparse.step(&z0, &u_prev).unwrap());
                assert_eq!(c.status, s.status, "N = {horizon}, k = {k}");
                if !s.status.is_ok() {
                    // The latent box cannot be met from this state (both forms say so).
                    assert_eq!(s.status, MpcStatus::Infeasible);
                    infeasible += 1;
                    continue;
                }
                assert!((c.u[0] - s.u[0]).abs() < 1e-5, "N = {horizon}, k = {k}: {} vs {}", c.u[0], s.u[0]);
                let (pc, ps) = (dense.planned_inputs().unwrap(), sparse.planned_inputs().unwrap());
                assert!(pc.iter().zip(ps).all(|(x, y)| (x - y).abs() < 1e-5), "N = {horizon}, k = {k}");
                let (lc, ls) = (dense.planned_latents().unwrap(), sparse.planned_latents().unwrap());
                assert!(lc.iter().zip(&ls).all(|(x, y)| (x - y).abs() < 1e-4), "N = {horizon}, k = {k}");
                active += usize::from(ps.iter().any(|u| u.abs() > 1.0 - 1e-6));
            }
            assert!((20..100).contains(&active), "bound active in {active} of 100 plans");
            assert!(infeasible < 20, "{infeasible} infeasible");
            assert_eq!(dense.fast_steps() + sparse.fast_steps(), 0);
        }
    }

    #[test]
    fn the_fast_path_serves_long_horizons_of_an_unstable_model() {
        // Pre-stabilised, the condensed Hessian of an unstable model at N = 50 factors.
        let a = [1.2, 0.1, 0.0, 0.0, 1.05, 0.3, 0.2, 0.0, 0.9];
        let b = [0.5, -0.3, 1.0];
        let qz = [2.0, 0.3, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 0.5];
        let cfg = MpcConfig { horizon: 50, r: 0.1, tol_gap: 1e-12, ..Default::default() };
        let mut mpc = Mpc::new(&a, &b, &qz, 3, 1, cfg).unwrap();
        let z0 = [1.0, -0.5, 0.3];
        mpc.step(&z0, &[0.0]).unwrap();
        assert_eq!(mpc.fast_steps(), 1);
        let reference = riccati_inputs(&a, &b, &qz, 0.1, 3, 50, &z0);
        let plan = mpc.planned_inputs().unwrap();
        assert!(plan.iter().zip(&reference).all(|(u, v)| (u - v).abs() < 1e-6), "{plan:?}");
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
