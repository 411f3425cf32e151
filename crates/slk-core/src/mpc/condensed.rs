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

use super::linalg::{cholesky, cholesky_into, cholesky_solve, csc, mm, symmetrised, tmm};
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
    /// stage weight `q_z` and terminal weight `q_n`. (Over 80 lines on purpose: the condensed
    /// matrices built in one pass over the horizon, each from the one before.)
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

/// The dual active-set method's work vectors, kept between steps (cleared and refilled, their
/// capacity reused), so a constrained step allocates nothing once they have grown.
#[derive(Debug, Clone, Default)]
pub(super) struct ActiveSetScratch {
    unconstrained: Vec<f64>,
    held: Vec<(usize, f64)>,
    lam: Vec<f64>,
    on: Vec<bool>,
    l: Vec<f64>,
    lt: Vec<f64>,
    y: Vec<f64>,
    r: Vec<f64>,
    w: Vec<f64>,
    /// `N_Aᵀ M N_A` and its factor, when the factor is rebuilt.
    sub: Vec<f64>,
    factor: Vec<f64>,
}

/// Which exact shortcut gave a step's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Shortcut {
    /// The unconstrained optimum met the bounds.
    Unconstrained,
    /// The dual active-set method's solution, with some inputs on their bounds, met the KKT
    /// conditions.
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
    /// The QP's solution under `|U_i| ≤ u_max` from the unconstrained optimum `u` (overwritten
    /// with the solution): `u` itself when it meets the bounds, else the dual active-set
    /// method's certified solution within `budget` steps per input (0: not tried). None when
    /// neither gives one.
    pub(super) fn solve_box(
        &self,
        u: &mut [f64],
        u_max: f64,
        budget: usize,
        s: &mut ActiveSetScratch,
    ) -> Option<Shortcut> {
        if u.iter().all(|v| v.abs() <= u_max) {
            return Some(Shortcut::Unconstrained);
        }
        if budget == 0 {
            return None;
        }
        let steps = budget.saturating_mul(u.len());
        self.dual_active_set(u, u_max, steps, s).then_some(Shortcut::ActiveSet)
    }

    /// The QP's solution by Goldfarb and Idnani's dual active-set method in the inputs' range
    /// space: from the unconstrained optimum, the most violated bound is added with a
    /// multiplier growing from 0 while the held ones keep their bounds,
    /// `U = U* − M N_A λ_A − M n_p λ_p`; a held bound whose multiplier reaches 0 first is freed
    /// (a partial step), else p joins the set (a full step). Each step raises the dual objective,
    /// so no set repeats and it ends in finitely many steps. The factor of `N_Aᵀ M N_A` grows a
    /// row per added bound and is rebuilt when one is freed. At the end the inputs are
    /// recomputed from the multipliers, `U = U* − M N_A λ_A`, and accepted (true, `u` the
    /// solution) when they meet the QP's optimality conditions: every multiplier ≥ 0, every
    /// held input at its bound and every free one within it. False after `max_steps` steps or
    /// when M is numerically singular on the set. (Over 80 lines on purpose: the method's loop
    /// in one place, in the order of the steps above, on the caller's scratch.)
    fn dual_active_set(&self, u: &mut [f64], u_max: f64, max_steps: usize, s: &mut ActiveSetScratch) -> bool {
        let nu = u.len();
        let m = &self.m;
        let tol = u_max * 1e-10;
        // The unconstrained optimum, held bounds (index, sign), their multipliers, and the
        // factor L (stride nu) of (N_Aᵀ M N_A)_{jk} = s_j s_k M_{jk}: the scratch's buffers,
        // refilled as fresh ones would start.
        let ActiveSetScratch { unconstrained, held, lam, on, l, lt, y, r, w, sub, factor } = s;
        let refill = |v: &mut Vec<f64>, n: usize| {
            v.clear();
            v.resize(n, 0.0);
        };
        unconstrained.clear();
        unconstrained.extend_from_slice(u);
        held.clear();
        held.reserve(nu);
        lam.clear();
        lam.reserve(nu);
        // A refactored set holds at most nu bounds: room for its largest matrices up front.
        sub.clear();
        sub.reserve(nu * nu);
        factor.clear();
        factor.reserve(nu * nu);
        on.clear();
        on.resize(nu, false);
        refill(l, nu * nu);
        refill(lt, nu * nu);
        refill(y, nu);
        refill(r, nu);
        refill(w, nu);
        let unconstrained = &unconstrained[..];
        let mut steps = 0usize;
        loop {
            // The most violated free bound.
            let mut pick = None;
            let mut worst = tol;
            for (i, v) in u.iter().enumerate() {
                if !on[i] && v.abs() - u_max > worst {
                    worst = v.abs() - u_max;
                    pick = Some(i);
                }
            }
            let Some(p) = pick else { return certify(m, u, w, unconstrained, u_max, held, lam, on) };
            let sp = u[p].signum();
            let mut lp = 0.0;
            loop {
                steps += 1;
                if steps > max_steps {
                    return false;
                }
                let k = held.len();
                // y = L⁻¹ b with b_j = s_j s_p M_{jp}, then r = L⁻ᵀ y, both by columns (Lᵀ's rows,
                // then L's), so each inner loop is a contiguous update rather than a chain of adds.
                for (ya, &(j, sj)) in y.iter_mut().zip(held.iter()) {
                    *ya = sj * sp * m[j * nu + p];
                }
                for c in 0..k {
                    let yc = y[c] / l[c * nu + c];
                    y[c] = yc;
                    for (ya, la) in y[c + 1..k].iter_mut().zip(&lt[c * nu + c + 1..c * nu + k]) {
                        *ya -= la * yc;
                    }
                }
                r[..k].copy_from_slice(&y[..k]);
                for c in (0..k).rev() {
                    let rc = r[c] / l[c * nu + c];
                    r[c] = rc;
                    for (ra, la) in r[..c].iter_mut().zip(&l[c * nu..c * nu + c]) {
                        *ra -= la * rc;
                    }
                }
                // The primal direction w = M n_p − M N_A r (rows of the symmetric M, so
                // contiguous) and the Schur complement n_pᵀ w.
                for (wi, mi) in w.iter_mut().zip(&m[p * nu..(p + 1) * nu]) {
                    *wi = sp * mi;
                }
                for (&(j, sj), rj) in held.iter().zip(&r[..k]) {
                    let c = sj * rj;
                    for (wi, mi) in w.iter_mut().zip(&m[j * nu..(j + 1) * nu]) {
                        *wi -= c * mi;
                    }
                }
                let schur = sp * w[p];
                if !(schur > 0.0 && schur.is_finite()) {
                    return false;
                }
                let full = (sp * u[p] - u_max) / schur;
                let (mut part, mut drop) = (f64::INFINITY, None);
                for (a, (&ra, &la)) in r[..k].iter().zip(lam.iter()).enumerate() {
                    if ra > 0.0 && la / ra < part {
                        part = la / ra;
                        drop = Some(a);
                    }
                }
                let t = full.min(part);
                for (ui, wi) in u.iter_mut().zip(w.iter()) {
                    *ui -= t * wi;
                }
                for (la, ra) in lam.iter_mut().zip(&r[..k]) {
                    *la -= t * ra;
                }
                lp += t;
                match drop {
                    Some(a) if part < full => {
                        on[held[a].0] = false;
                        held.remove(a);
                        lam.remove(a);
                        if !refactor(m, nu, held, l, lt, sub, factor) {
                            return false;
                        }
                    }
                    _ => {
                        // The new row of L is yᵀ with diagonal √(n_pᵀ w).
                        l[k * nu..k * nu + k].copy_from_slice(&y[..k]);
                        l[k * nu + k] = schur.sqrt();
                        for (c, yc) in y[..k].iter().enumerate() {
                            lt[c * nu + k] = *yc;
                        }
                        lt[k * nu + k] = schur.sqrt();
                        held.push((p, sp));
                        lam.push(lp);
                        on[p] = true;
                        u[p] = sp * u_max;
                        break;
                    }
                }
            }
        }
    }
}

/// The dual active-set method's end: `u = U* − M N_A λ_A` from the multipliers `lam` of
/// `held` (`on` marks them), then the QP's optimality conditions to rounding: every multiplier
/// ≥ 0, every held input at its own bound and every free one within it, each to 1e-12 of the size
/// of the terms its value sums, `|U*_i| + Σ_j |M_ij λ_j|` (a backward-error test: M is badly
/// conditioned for unstable models, where the multipliers reach 1e11 and those terms 1e15).
/// True when they hold, with the held inputs set to their bounds and the free ones clamped.
#[allow(clippy::too_many_arguments)] // the method's state, as it ends
fn certify(
    m: &[f64],
    u: &mut [f64],
    scale: &mut [f64],
    unconstrained: &[f64],
    u_max: f64,
    held: &[(usize, f64)],
    lam: &[f64],
    on: &[bool],
) -> bool {
    let nu = u.len();
    if !lam.iter().all(|l| *l >= 0.0) {
        return false;
    }
    u.copy_from_slice(unconstrained);
    for (s, x) in scale.iter_mut().zip(unconstrained) {
        *s = x.abs();
    }
    for (&(j, sj), &lj) in held.iter().zip(lam) {
        let c = sj * lj;
        for ((ui, si), mi) in u.iter_mut().zip(scale.iter_mut()).zip(&m[j * nu..(j + 1) * nu]) {
            *ui -= c * mi;
            *si += (c * mi).abs();
        }
    }
    let slack = |i: usize| CERTIFY_REL * scale[i].max(u_max);
    let at_bounds = held.iter().all(|&(j, sj)| (u[j] - sj * u_max).abs() <= slack(j));
    let within = u.iter().zip(on).enumerate().all(|(i, (v, &h))| h || v.abs() <= u_max + slack(i));
    if !(at_bounds && within) {
        return false;
    }
    for &(j, sj) in held {
        u[j] = sj * u_max;
    }
    for v in u.iter_mut() {
        *v = v.clamp(-u_max, u_max);
    }
    true
}

/// Relative tolerance of the dual active-set method's certificate (measured at d = 4, N = 20 on
/// the benchmark's states: the recomputed held inputs sit within 2.5e-16 of the terms' size).
const CERTIFY_REL: f64 = 1e-12;

/// The lower Cholesky factor (stride nu) of `(N_Aᵀ M N_A)_{jk} = s_j s_k M_{jk}` over `held`,
/// its transpose in `lt` (the factor is rebuilt only when a bound is freed); false when it is
/// not numerically positive definite.
fn refactor(
    m: &[f64],
    nu: usize,
    held: &[(usize, f64)],
    l: &mut [f64],
    lt: &mut [f64],
    sub: &mut Vec<f64>,
    f: &mut Vec<f64>,
) -> bool {
    let k = held.len();
    sub.clear();
    sub.extend(held.iter().flat_map(|&(i, si)| held.iter().map(move |&(j, sj)| si * sj * m[i * nu + j])));
    if !cholesky_into(sub, k, f) {
        return false;
    }
    for a in 0..k {
        for b in 0..=a {
            l[a * nu + b] = f[a * k + b];
            lt[b * nu + a] = f[a * k + b];
        }
    }
    true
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
