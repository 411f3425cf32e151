//! Small dense linear algebra for the MPC's set-up: row-major products, Cholesky, Gaussian
//! elimination, the discrete Riccati equation, and triplets to column-compressed form.

use clarabel::algebra::CscMatrix;

use super::MpcError;

/// `A B` for A (n × k) and B (k × m), row-major.
pub(super) fn mm(a: &[f64], b: &[f64], n: usize, k: usize, m: usize) -> Vec<f64> {
    let mut c = vec![0.0; n * m];
    for i in 0..n {
        for l in 0..k {
            let x = a[i * k + l];
            if x != 0.0 {
                for j in 0..m {
                    c[i * m + j] += x * b[l * m + j];
                }
            }
        }
    }
    c
}

/// `Aᵀ B` for A (k × n) and B (k × m), row-major.
pub(super) fn tmm(a: &[f64], b: &[f64], k: usize, n: usize, m: usize) -> Vec<f64> {
    let mut c = vec![0.0; n * m];
    for l in 0..k {
        for i in 0..n {
            let x = a[l * n + i];
            if x != 0.0 {
                for j in 0..m {
                    c[i * m + j] += x * b[l * m + j];
                }
            }
        }
    }
    c
}

/// `(W + Wᵀ) / 2` of a d × d matrix.
pub(super) fn symmetrised(w: &[f64], d: usize) -> Vec<f64> {
    (0..d * d).map(|x| 0.5 * (w[x] + w[(x % d) * d + x / d])).collect()
}

/// Lower Cholesky factor of the n × n symmetric positive-definite `h`, or None.
pub(super) fn cholesky(h: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = Vec::new();
    cholesky_into(h, n, &mut l).then_some(l)
}

/// [`cholesky`] into `l` (cleared and refilled, its capacity reused); false when `h` is not
/// numerically positive definite.
pub(super) fn cholesky_into(h: &[f64], n: usize, l: &mut Vec<f64>) -> bool {
    l.clear();
    l.resize(n * n, 0.0);
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = h[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return false;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place for every column of the n × m matrix `b` (row-major).
pub(super) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64], m: usize) {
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

/// Column-compressed matrix from (row, col, value) triplets; duplicates are summed, explicit
/// zeros kept so that the sparsity pattern does not depend on the values.
pub(super) fn csc(m: usize, n: usize, mut t: Vec<(usize, usize, f64)>) -> CscMatrix<f64> {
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

/// The gain `K = (r I + BᵀPB)⁻¹ BᵀPA` (q × d) of the cost-to-go P, or None if singular.
pub(super) fn lqr_gain(a: &[f64], b: &[f64], p: &[f64], r: f64, d: usize, q: usize) -> Option<Vec<f64>> {
    let pa = mm(p, a, d, d, d);
    let pb = mm(p, b, d, d, q);
    let mut s = tmm(b, &pb, d, q, q);
    for i in 0..q {
        s[i * q + i] += r;
    }
    let mut g = tmm(b, &pa, d, q, d);
    solve(&mut s, &mut g, q, d)
}

/// The stabilising solution of `P = Q + AᵀPA − AᵀPB (r I + BᵀPB)⁻¹ BᵀPA` by fixed-point
/// iteration from P = Q (symmetrised), or an error if it does not settle.
pub(super) fn riccati(
    a: &[f64],
    b: &[f64],
    q_z: &[f64],
    r: f64,
    d: usize,
    q: usize,
) -> Result<Vec<f64>, MpcError> {
    let fail = Err(MpcError::InvalidConfig {
        field: "terminal",
        reason: "the Riccati iteration did not converge (is (A, B) stabilisable and r > 0?)",
    });
    if r <= 0.0 {
        return fail;
    }
    let mut p = symmetrised(q_z, d);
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
pub(super) fn solve(s: &mut [f64], g: &mut [f64], q: usize, d: usize) -> Option<Vec<f64>> {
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
