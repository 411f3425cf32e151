//! The condensed problem over the inputs alone, pre-stabilised: `u_t = −K z_t + v_t` with K the
//! latent model's own LQR gain, so the prediction matrices are powers of the stable `A − B K`
//! rather than of a possibly unstable `A` (whose N-th power makes the plain condensed Hessian
//! numerically singular). With V = (v_0, …, v_{N−1}) the decision variables:
//!
//! ```text
//! U = S_u V + T_u z0,   Z = (z_1, …, z_N) = S_z V + T_z z0
//! cost = Vᵀ H V + 2 Vᵀ (F_z z0 − F_t z* − F_u u_prev) + const
//! ```
//!
//! It gives both the exact fast path (the unconstrained optimum, `U = k_z z0 + k_t z* + k_u
//! u_prev`) and the condensed QP on Clarabel (N·q variables, the input bounds and latent box as
//! rows affine in z0).

use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::linalg::{cholesky, cholesky_solve, csc, mm, symmetrised, tmm};
use super::{MpcConfig, MpcError};

/// The pre-stabilised prediction matrices and the condensed cost.
#[derive(Debug, Clone)]
pub(super) struct Prediction {
    d: usize,
    q: usize,
    n: usize,
    /// N·q × N·q.
    s_u: Vec<f64>,
    /// N·q × d.
    t_u: Vec<f64>,
    /// N·d × N·q.
    s_z: Vec<f64>,
    /// N·d × d.
    t_z: Vec<f64>,
    /// N·q × N·q, symmetric.
    h: Vec<f64>,
    /// N·q × d.
    f_z: Vec<f64>,
    /// N·q × d.
    f_t: Vec<f64>,
    /// N·q × q.
    f_u: Vec<f64>,
}

impl Prediction {
    /// The prediction matrices of `(A, B)` under the pre-stabilising gain `k` (q × d), with
    /// stage weight `q_z` and terminal weight `q_n`.
    #[allow(clippy::too_many_arguments)] // the problem's data, as Mpc::new receives it
    pub(super) fn new(
        a: &[f64],
        b: &[f64],
        k: &[f64],
        q_z: &[f64],
        q_n: &[f64],
        d: usize,
        q: usize,
        cfg: &MpcConfig,
    ) -> Prediction {
        let n = cfg.horizon;
        let nu = n * q;
        // A_c = A − B K.
        let bk = mm(b, k, d, q, d);
        let ac: Vec<f64> = a.iter().zip(&bk).map(|(x, y)| x - y).collect();
        // Φ_t = A_c^t and Γ_t (d × nu) with Γ_0 = 0, Γ_t = A_c Γ_{t−1} + B E_{t−1}.
        let (mut phi, mut gamma) = (vec![0.0; d * d], vec![0.0; d * nu]);
        for i in 0..d {
            phi[i * d + i] = 1.0;
        }
        let (mut s_u, mut t_u) = (vec![0.0; nu * nu], vec![0.0; nu * d]);
        let (mut s_z, mut t_z) = (vec![0.0; n * d * nu], vec![0.0; n * d * d]);
        for t in 0..n {
            // u_t = −K z_t + v_t.
            let kg = mm(k, &gamma, q, d, nu);
            let kp = mm(k, &phi, q, d, d);
            for i in 0..q {
                let row = t * q + i;
                for c in 0..nu {
                    s_u[row * nu + c] = -kg[i * nu + c];
                }
                s_u[row * nu + row] += 1.0;
                for c in 0..d {
                    t_u[row * d + c] = -kp[i * d + c];
                }
            }
            // z_{t+1}.
            let mut next = mm(&ac, &gamma, d, d, nu);
            for i in 0..d {
                for j in 0..q {
                    next[i * nu + t * q + j] += b[i * q + j];
                }
            }
            gamma = next;
            phi = mm(&ac, &phi, d, d, d);
            s_z[t * d * nu..(t + 1) * d * nu].copy_from_slice(&gamma);
            t_z[t * d * d..(t + 1) * d * d].copy_from_slice(&phi);
        }
        // W̄ = blockdiag(Q_z, …, Q_z, Q_N); R̃ = r I + r_Δ DᵀD (D the first differences).
        let (ws, wn) = (symmetrised(q_z, d), symmetrised(q_n, d));
        let mut wz = vec![0.0; n * d * nu];
        let mut wt = vec![0.0; n * d * d];
        let mut w1 = vec![0.0; n * d * d];
        for t in 0..n {
            let w = if t + 1 == n { &wn } else { &ws };
            let blk = |m: &[f64], cols: usize| m[t * d * cols..(t + 1) * d * cols].to_vec();
            wz[t * d * nu..(t + 1) * d * nu].copy_from_slice(&mm(w, &blk(&s_z, nu), d, d, nu));
            wt[t * d * d..(t + 1) * d * d].copy_from_slice(&mm(w, &blk(&t_z, d), d, d, d));
            w1[t * d * d..(t + 1) * d * d].copy_from_slice(w);
        }
        let mut r_t = vec![0.0; nu * nu];
        for s in 0..n {
            let rate_terms = if s + 1 < n { 2.0 } else { 1.0 };
            for j in 0..q {
                let i = s * q + j;
                r_t[i * nu + i] = cfg.r + cfg.r_delta * rate_terms;
                if s > 0 {
                    r_t[i * nu + i - q] = -cfg.r_delta;
                    r_t[(i - q) * nu + i] = -cfg.r_delta;
                }
            }
        }
        let rs = mm(&r_t, &s_u, nu, nu, nu);
        let rt = mm(&r_t, &t_u, nu, nu, d);
        let add =
            |x: Vec<f64>, y: Vec<f64>| -> Vec<f64> { x.into_iter().zip(y).map(|(p, q)| p + q).collect() };
        let mut h = add(tmm(&s_z, &wz, n * d, nu, nu), tmm(&s_u, &rs, nu, nu, nu));
        for i in 0..nu {
            for j in 0..i {
                let v = 0.5 * (h[i * nu + j] + h[j * nu + i]);
                h[i * nu + j] = v;
                h[j * nu + i] = v;
            }
        }
        let f_z = add(tmm(&s_z, &wt, n * d, nu, d), tmm(&s_u, &rt, nu, nu, d));
        let f_t = tmm(&s_z, &w1, n * d, nu, d);
        let f_u: Vec<f64> = s_u[..q * nu].iter().map(|v| cfg.r_delta * v).collect();
        let f_u = transpose(&f_u, q, nu);
        Prediction { d, q, n, s_u, t_u, s_z, t_z, h, f_z, f_t, f_u }
    }

    /// `U = S_u V + T_u z0` and `Z = S_z V + T_z z0`.
    fn plan(&self, v: &[f64], z0: &[f64], us: &mut Vec<f64>, zs: &mut Vec<f64>) {
        let (d, nu) = (self.d, self.n * self.q);
        let affine = |s: &[f64], t: &[f64], rows: usize, out: &mut Vec<f64>| {
            out.clear();
            out.extend((0..rows).map(|r| {
                (0..nu).map(|c| s[r * nu + c] * v[c]).sum::<f64>()
                    + (0..d).map(|c| t[r * d + c] * z0[c]).sum::<f64>()
            }));
        };
        affine(&self.s_u, &self.t_u, nu, us);
        affine(&self.s_z, &self.t_z, self.n * d, zs);
    }
}

fn transpose(m: &[f64], r: usize, c: usize) -> Vec<f64> {
    (0..r * c).map(|x| m[(x % r) * c + x / r]).collect()
}

/// The unconstrained optimum, `U = k_z z0 + k_0 + k_u u_prev` with `k_0 = k_t z*`.
#[derive(Debug, Clone)]
pub(super) struct FastPath {
    /// (N·q) × d.
    k_z: Vec<f64>,
    /// N·q (rebuilt when the target changes).
    k_0: Vec<f64>,
    /// (N·q) × q.
    k_u: Vec<f64>,
    /// (N·q) × d.
    k_t: Vec<f64>,
    /// The inverse of the Hessian in the inputs, `S_u H⁻¹ S_uᵀ` ((N·q) × (N·q)), for the
    /// optimum with some inputs held at their bounds.
    m: Vec<f64>,
}

/// Which exact shortcut gave a step's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Shortcut {
    /// The unconstrained optimum met the bounds.
    Unconstrained,
    /// The optimum with a guessed set of inputs on their bounds met the KKT conditions.
    ActiveSet,
}

impl FastPath {
    /// The unconstrained optimum's gains, or None when the condensed Hessian is not positive
    /// definite (r = 0 with a degenerate B, say).
    pub(super) fn new(p: &Prediction) -> Option<FastPath> {
        let (d, q, nu) = (p.d, p.q, p.n * p.q);
        let l = cholesky(&p.h, nu)?;
        // V = −H⁻¹ F_z z0 + H⁻¹ F_t z* + H⁻¹ F_u u_prev, then U = S_u V + T_u z0.
        let mut vz = p.f_z.clone();
        cholesky_solve(&l, nu, &mut vz, d);
        let mut vt = p.f_t.clone();
        cholesky_solve(&l, nu, &mut vt, d);
        let mut vu = p.f_u.clone();
        cholesky_solve(&l, nu, &mut vu, q);
        let k_z: Vec<f64> = mm(&p.s_u, &vz, nu, nu, d).iter().zip(&p.t_u).map(|(x, t)| t - x).collect();
        let k_t = mm(&p.s_u, &vt, nu, nu, d);
        let k_u = mm(&p.s_u, &vu, nu, nu, q);
        let mut y = transpose(&p.s_u, nu, nu);
        cholesky_solve(&l, nu, &mut y, nu);
        let mut m = mm(&p.s_u, &y, nu, nu, nu);
        for i in 0..nu {
            for j in 0..i {
                let v = 0.5 * (m[i * nu + j] + m[j * nu + i]);
                m[i * nu + j] = v;
                m[j * nu + i] = v;
            }
        }
        let fin = |v: &[f64]| v.iter().all(|x| x.is_finite());
        (fin(&k_z) && fin(&k_t) && fin(&k_u) && fin(&m)).then(|| FastPath {
            k_z,
            k_0: vec![0.0; nu],
            k_u,
            k_t,
            m,
        })
    }

    /// Moves the target.
    pub(super) fn set_target(&mut self, z_star: &[f64]) {
        let d = z_star.len();
        for (r, k0) in self.k_0.iter_mut().enumerate() {
            *k0 = (0..d).map(|c| self.k_t[r * d + c] * z_star[c]).sum();
        }
    }

    /// The unconstrained optimum U for `z0` and `u_prev`.
    pub(super) fn inputs(&self, z0: &[f64], u_prev: &[f64], out: &mut Vec<f64>) {
        let (d, q) = (z0.len(), u_prev.len());
        out.clear();
        out.extend(self.k_0.iter().enumerate().map(|(r, &k0)| {
            k0 + (0..d).map(|c| self.k_z[r * d + c] * z0[c]).sum::<f64>()
                + (0..q).map(|c| self.k_u[r * q + c] * u_prev[c]).sum::<f64>()
        }));
    }
}

impl FastPath {
    /// The QP's solution under `|U_i| ≤ u_max` when a short active-set search
    /// certifies it, starting from the unconstrained optimum `u` (overwritten with the
    /// solution): with the inputs of a set A held at their bounds, the rest is
    /// `U = U* + M_{:,A} μ` with `M_AA μ = b_A − U*_A`, and by convexity it is the QP's solution
    /// when every free input is within its bound and every held one's gradient `μ_i` pushes
    /// outwards. The first set is `guess` (the previous step's bound inputs, shifted by one
    /// period) with every input the unconstrained optimum puts outside its bound; when that
    /// search ends (`max_rounds` rounds, a set seen before, or its work budget) without a
    /// certificate, a second starts from the bound inputs of a few sweeps of dual coordinate
    /// ascent, and a third from those of a longer ascent. None when none certifies.
    pub(super) fn solve_box(
        &self,
        u: &mut [f64],
        u_max: f64,
        max_rounds: usize,
        guess: &[(usize, f64)],
    ) -> Option<Shortcut> {
        let nu = u.len();
        if u.iter().all(|v| v.abs() <= u_max) {
            return Some(Shortcut::Unconstrained);
        }
        // Held inputs with their sign, in index order.
        let mut held: Vec<(usize, f64)> = guess.iter().copied().filter(|&(i, _)| i < nu).collect();
        for (i, v) in u.iter().enumerate() {
            if v.abs() > u_max {
                match held.iter_mut().find(|(j, _)| *j == i) {
                    Some(h) => h.1 = v.signum(),
                    None => held.push((i, v.signum())),
                }
            }
        }
        let unconstrained = u.to_vec();
        if self.search(u, &unconstrained, u_max, max_rounds, held, SEARCH_WORK) {
            return Some(Shortcut::ActiveSet);
        }
        if max_rounds == 0 {
            return None;
        }
        let mut dual = Dual { u: unconstrained.clone(), nu: vec![0.0; nu], converged: false };
        self.dual_sweeps(&mut dual, u_max, DUAL_SWEEPS);
        u.copy_from_slice(&unconstrained);
        if self.search(u, &unconstrained, u_max, max_rounds, dual.held(), SEARCH_WORK) {
            return Some(Shortcut::ActiveSet);
        }
        // The third start goes on with the same ascent (a converged one would give the same set).
        let sweeps = LONG_DUAL_WORK / (nu * nu).max(1);
        if dual.converged || sweeps <= DUAL_SWEEPS {
            return None;
        }
        self.dual_sweeps(&mut dual, u_max, sweeps - DUAL_SWEEPS);
        let held = dual.held();
        u.copy_from_slice(&unconstrained);
        self.search(u, &unconstrained, u_max, max_rounds, held, SEARCH_WORK).then_some(Shortcut::ActiveSet)
    }

    /// The active-set search from `held`; true (and `u` the solution) on a certificate. It
    /// stops after `max_rounds` rounds, at a set seen before, or once its factorisations and
    /// products have cost `work` multiply-adds.
    fn search(
        &self,
        u: &mut [f64],
        unconstrained: &[f64],
        u_max: f64,
        max_rounds: usize,
        mut held: Vec<(usize, f64)>,
        work: usize,
    ) -> bool {
        let mut spent = 0usize;
        let nu = u.len();
        let slack = u_max * 1e-12;
        held.sort_unstable_by_key(|&(i, _)| i);
        let mut seen = vec![fingerprint(&held)];
        let mut mu = Vec::with_capacity(nu);
        let mut sub = Vec::with_capacity(nu * nu);
        for _ in 0..max_rounds {
            if held.is_empty() {
                return false;
            }
            let k = held.len();
            spent = spent.saturating_add(k * k * k / 6 + k * k + nu * k);
            if spent > work {
                return false;
            }
            // M_AA μ = b_A − U*_A.
            sub.clear();
            for &(i, _) in &held {
                sub.extend(held.iter().map(|&(j, _)| self.m[i * nu + j]));
            }
            let Some(l) = cholesky(&sub, k) else { return false };
            mu.clear();
            mu.extend(held.iter().map(|&(i, s)| s * u_max - unconstrained[i]));
            cholesky_solve(&l, k, &mut mu, 1);
            for (r, out) in u.iter_mut().enumerate() {
                *out = unconstrained[r]
                    + held.iter().zip(&mu).map(|(&(j, _), m)| self.m[r * nu + j] * m).sum::<f64>();
            }
            // The gradient on a held input is μ_i: it must not point into the box.
            let keep: Vec<bool> = held.iter().zip(&mu).map(|(&(_, s), &m)| s * m <= 0.0).collect();
            let wrong = keep.contains(&false);
            let outside: Vec<(usize, f64)> = u
                .iter()
                .enumerate()
                .filter(|&(i, v)| v.abs() > u_max + slack && !held.iter().any(|&(j, _)| j == i))
                .map(|(i, v)| (i, v.signum()))
                .collect();
            if !wrong && outside.is_empty() {
                for &(i, s) in &held {
                    u[i] = s * u_max;
                }
                return true;
            }
            // Free every held input whose gradient points into the box, hold every free one
            // outside its bound (the primal–dual active-set rule); stop when a set repeats.
            let mut kept = keep.iter();
            held.retain(|_| kept.next() == Some(&true));
            held.extend(outside);
            held.sort_unstable_by_key(|&(i, _)| i);
            let print = fingerprint(&held);
            if seen.contains(&print) {
                return false;
            }
            seen.push(print);
        }
        false
    }

    /// `sweeps` more sweeps of dual coordinate ascent (Hildreth's method) on `dual`, started at
    /// the unconstrained optimum: `U = U* − M ν`, each ν_i in turn set to the value that puts
    /// U_i on its bound with the sign of a multiplier (ν_i > 0: upper), or 0; stops early once
    /// a sweep changes nothing beyond the tolerance (`dual.converged`).
    fn dual_sweeps(&self, dual: &mut Dual, u_max: f64, sweeps: usize) {
        let Dual { u, nu: nu_, converged } = dual;
        let nu = u.len();
        for _ in 0..sweeps {
            let mut change = 0.0f64;
            for i in 0..nu {
                let mii = self.m[i * nu + i];
                if mii.is_nan() || mii <= 0.0 {
                    continue;
                }
                let (up, lo) = (nu_[i] + (u[i] - u_max) / mii, nu_[i] + (u[i] + u_max) / mii);
                let new = if up > 0.0 {
                    up
                } else if lo < 0.0 {
                    lo
                } else {
                    0.0
                };
                let delta = new - nu_[i];
                if delta != 0.0 {
                    for (r, ur) in u.iter_mut().enumerate() {
                        *ur -= self.m[r * nu + i] * delta;
                    }
                    nu_[i] = new;
                    change = change.max((delta * mii).abs());
                }
            }
            if change <= u_max * 1e-9 {
                *converged = true;
                return;
            }
        }
    }
}

/// The state of the fast path's dual coordinate ascent: the inputs and the multipliers.
struct Dual {
    u: Vec<f64>,
    nu: Vec<f64>,
    converged: bool,
}

impl Dual {
    /// The inputs on their bounds (a nonzero multiplier), with the bound's sign.
    fn held(&self) -> Vec<(usize, f64)> {
        self.nu.iter().enumerate().filter(|(_, v)| **v != 0.0).map(|(i, v)| (i, v.signum())).collect()
    }
}

/// Sweeps of dual coordinate ascent behind the fast path's second start.
const DUAL_SWEEPS: usize = 50;

/// Work (multiply-adds, about N² a sweep) of the dual ascent behind the fast path's third
/// start: 200 sweeps at N = 20, none at N = 50 (where it would not exceed the second start's
/// sweeps). Measured on the benchmark's d = 4, N = 20 states: 200 sweeps certify 7 of the 15
/// states the first two starts leave, 1000 sweeps 9 at a higher cost; on the rest the ascent
/// has not converged. At N = 50 the same 200 sweeps raised the median step by 46 %.
const LONG_DUAL_WORK: usize = 200 * 20 * 20;

/// Work (multiply-adds) each active-set search may spend: twenty rounds of twenty held inputs,
/// about the cost of a few interior-point iterations at d = 4, N = 20; at N = 50, where a round
/// factors up to 50 held inputs, a search gives up after two or three rounds (measured: without
/// the budget the searches cost more at N = 50 than the solves they save).
const SEARCH_WORK: usize = 20 * (20 * 20 * 20 / 6 + 20 * 20 + 20 * 20);

/// A hash of a set of held inputs and their signs (FNV-1a), to notice a search that cycles.
fn fingerprint(held: &[(usize, f64)]) -> u64 {
    held.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &(i, s)| {
        let x = (i as u64) << 1 | u64::from(s > 0.0);
        (h ^ x).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// One inequality row `sign · (S[row] V + T[row] z0) ≤ bound` of the condensed QP.
#[derive(Debug, Clone, Copy)]
struct Row {
    /// A latent row (S_z, T_z) rather than an input row (S_u, T_u).
    latent: bool,
    row: usize,
    sign: f64,
    bound: f64,
}

/// The condensed QP on a persistent Clarabel solver.
pub(super) struct CondensedQp {
    pred: Prediction,
    rows: Vec<Row>,
    q_vec: Vec<f64>,
    b_vec: Vec<f64>,
    solver: DefaultSolver<f64>,
}

impl CondensedQp {
    /// The QP of `pred` with the bounds of `cfg`, solver settings `settings`.
    pub(super) fn new(
        pred: Prediction,
        cfg: &MpcConfig,
        settings: DefaultSettings<f64>,
    ) -> Result<CondensedQp, MpcError> {
        let (d, q, n) = (pred.d, pred.q, pred.n);
        let nu = n * q;
        // Cost ½ Vᵀ(2H)V: the upper triangle, every entry kept.
        let mut pt = Vec::with_capacity(nu * (nu + 1) / 2);
        for i in 0..nu {
            for j in i..nu {
                pt.push((i, j, 2.0 * pred.h[i * nu + j]));
            }
        }
        let p_mat = csc(nu, nu, pt);
        let mut rows = Vec::new();
        if cfg.u_max.is_finite() {
            for row in 0..nu {
                for sign in [1.0, -1.0] {
                    rows.push(Row { latent: false, row, sign, bound: cfg.u_max });
                }
            }
        }
        if let Some((lo, hi)) = &cfg.latent_box {
            for t in 0..n {
                for i in 0..d {
                    let row = t * d + i;
                    if hi[i].is_finite() {
                        rows.push(Row { latent: true, row, sign: 1.0, bound: hi[i] });
                    }
                    if lo[i].is_finite() {
                        rows.push(Row { latent: true, row, sign: -1.0, bound: -lo[i] });
                    }
                }
            }
        }
        // S_u is lower block-triangular (u_t depends on v_0..v_t), S_z strictly so: only
        // those entries are stored, so the pattern does not depend on the values.
        let mut at = Vec::new();
        for (m, r) in rows.iter().enumerate() {
            let (s, t) = if r.latent { (&pred.s_z, r.row / d) } else { (&pred.s_u, r.row / q) };
            for c in 0..(t + 1) * q {
                at.push((m, c, r.sign * s[r.row * nu + c]));
            }
        }
        let a_mat = csc(rows.len(), nu, at);
        let b_vec: Vec<f64> = rows.iter().map(|r| r.bound).collect();
        let cones = if rows.is_empty() { vec![] } else { vec![SupportedConeT::NonnegativeConeT(rows.len())] };
        let q_vec = vec![0.0; nu];
        let solver = DefaultSolver::new(&p_mat, &q_vec, &a_mat, &b_vec, &cones, settings)
            .map_err(|e| MpcError::Solver(format!("{e:?}")))?;
        Ok(CondensedQp { pred, rows, q_vec, b_vec, solver })
    }

    /// The solver settings of an MPC configuration.
    pub(super) fn settings(cfg: &MpcConfig) -> Result<DefaultSettings<f64>, MpcError> {
        DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .max_iter(cfg.max_iter)
            .tol_gap_abs(cfg.tol_gap)
            .tol_gap_rel(cfg.tol_gap)
            .iterative_refinement_enable(cfg.refine)
            .build()
            .map_err(|e| MpcError::Solver(e.to_string()))
    }

    /// Solves from `z0`; on success writes the plan's inputs and latents.
    pub(super) fn solve(
        &mut self,
        z0: &[f64],
        u_prev: &[f64],
        target: &[f64],
        us: &mut Vec<f64>,
        zs: &mut Vec<f64>,
    ) -> Result<(SolverStatus, u32), MpcError> {
        let p = &self.pred;
        let (d, q, nu) = (p.d, p.q, p.n * p.q);
        for (r, qv) in self.q_vec.iter_mut().enumerate() {
            *qv = 2.0
                * ((0..d).map(|c| p.f_z[r * d + c] * z0[c] - p.f_t[r * d + c] * target[c]).sum::<f64>()
                    - (0..q).map(|c| p.f_u[r * q + c] * u_prev[c]).sum::<f64>());
        }
        for (b, r) in self.b_vec.iter_mut().zip(&self.rows) {
            let t = if r.latent { &p.t_z } else { &p.t_u };
            *b = r.bound - r.sign * (0..d).map(|c| t[r.row * d + c] * z0[c]).sum::<f64>();
        }
        self.solver.update_q(&self.q_vec).map_err(|e| MpcError::Solver(e.to_string()))?;
        self.solver.update_b(&self.b_vec).map_err(|e| MpcError::Solver(e.to_string()))?;
        self.solver.solve();
        let sol = &self.solver.solution;
        if matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            p.plan(&sol.x[..nu], z0, us, zs);
        }
        Ok((sol.status, sol.iterations))
    }
}
