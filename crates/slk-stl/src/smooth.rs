//! Smooth robustness (log-sum-exp soft min/max with a temperature) and its exact gradient with
//! respect to every trace sample, by reverse accumulation over the formula's nodes.
//!
//! `softmin_τ(v) = −(1/τ) ln Σ exp(−τ v_i)`, computed as `m − (1/τ) ln Σ exp(−τ (v_i − m))`
//! with m = min v; it lies below min v by at most ln(n)/τ and tends to it as τ → ∞. Its
//! derivative is the weight `exp(−τ (v_i − softmin))`. Until uses the chained form
//! `P_{j+1} = softmin(P_j, φ_j)`, equal to the n-ary soft min, so value and gradient are
//! O(n·w) per operator.

use crate::ast::Formula;
use crate::compile::{Op, Program, check_finite, compile};
use crate::error::{Error, Result};
use crate::eval::columns;
use crate::trace::{Params, Trace};

#[derive(Clone, Copy)]
struct Soft {
    tau: f64,
}

impl Soft {
    /// Soft min (`sign` = 1) or soft max (`sign` = −1) of `v`; empty → +∞ / −∞.
    fn reduce(&self, v: impl Iterator<Item = f64> + Clone, sign: f64) -> f64 {
        // Work with u = sign · v: soft max of v is −(soft min of −v).
        let m = v.clone().map(|x| sign * x).fold(f64::INFINITY, f64::min);
        if !m.is_finite() {
            return sign * m;
        }
        let sum: f64 = v.map(|x| (-self.tau * (sign * x - m)).exp()).sum();
        sign * (m - sum.ln() / self.tau)
    }

    /// d(soft op)/d(v_i) given the op's value `s`.
    #[inline]
    fn weight(&self, v: f64, s: f64, sign: f64) -> f64 {
        if !s.is_finite() || !v.is_finite() { 0.0 } else { (-self.tau * sign * (v - s)).exp() }
    }
}

fn window(k: usize, a: usize, b: usize, n: usize) -> core::ops::Range<usize> {
    let lo = k.saturating_add(a).min(n);
    let hi = k.saturating_add(b).saturating_add(1).min(n);
    lo..hi.max(lo)
}

/// Smooth until at k: returns (value, c_j values, P_j values) over the window.
fn until_at(s: Soft, phi: &[f64], psi: &[f64], k: usize, a: usize, b: usize) -> (f64, Vec<f64>, Vec<f64>) {
    let n = phi.len();
    let w = window(k, a, b, n);
    let mut p = f64::INFINITY; // soft min of φ over k..j (empty: +∞)
    let mut i = k;
    let (mut cs, mut ps) = (Vec::with_capacity(w.len()), Vec::with_capacity(w.len()));
    for j in w.clone() {
        while i < j {
            p = s.reduce([p, phi[i]].into_iter(), 1.0);
            i += 1;
        }
        ps.push(p);
        cs.push(s.reduce([psi[j], p].into_iter(), 1.0));
    }
    (s.reduce(cs.iter().copied(), -1.0), cs, ps)
}

fn eval_nodes(prog: &Program, cols: &[&[f64]], n: usize, s: Soft) -> Result<Vec<Vec<f64>>> {
    let mut out: Vec<Vec<f64>> = Vec::with_capacity(prog.ops.len());
    for op in &prog.ops {
        let v: Vec<f64> = match op {
            Op::True => vec![f64::INFINITY; n],
            Op::False => vec![f64::NEG_INFINITY; n],
            Op::Pred { lhs, rhs, flip, text } => {
                let v: Vec<f64> = (0..n)
                    .map(|k| {
                        let (l, r) = (lhs.eval(cols, k), rhs.eval(cols, k));
                        if *flip { r - l } else { l - r }
                    })
                    .collect();
                check_finite(text, &v)?;
                v
            }
            Op::Not(c) => out[*c].iter().map(|v| -v).collect(),
            Op::And(x, y) => (0..n).map(|k| s.reduce([out[*x][k], out[*y][k]].into_iter(), 1.0)).collect(),
            Op::Or(x, y) => (0..n).map(|k| s.reduce([out[*x][k], out[*y][k]].into_iter(), -1.0)).collect(),
            Op::Implies(x, y) => {
                (0..n).map(|k| s.reduce([-out[*x][k], out[*y][k]].into_iter(), -1.0)).collect()
            }
            Op::Always(a, b, c) => {
                (0..n).map(|k| s.reduce(out[*c][window(k, *a, *b, n)].iter().copied(), 1.0)).collect()
            }
            Op::Eventually(a, b, c) => {
                (0..n).map(|k| s.reduce(out[*c][window(k, *a, *b, n)].iter().copied(), -1.0)).collect()
            }
            Op::Until(a, b, x, y) => (0..n).map(|k| until_at(s, &out[*x], &out[*y], k, *a, *b).0).collect(),
        };
        out.push(v);
    }
    Ok(out)
}

/// The temperatures the smooth semantics accepts: below 1e-300 the soft min's `ln(n) / τ`
/// overflows to an infinity (with a zero gradient), above 1e300 its exponent does.
pub const TEMPERATURES: core::ops::RangeInclusive<f64> = 1e-300..=1e300;

fn soft(temperature: f64) -> Result<Soft> {
    if TEMPERATURES.contains(&temperature) {
        Ok(Soft { tau: temperature })
    } else {
        Err(Error::Temperature(temperature))
    }
}

/// Smooth robustness at every time index with soft min/max of the given temperature.
pub fn smooth_robustness(f: &Formula, trace: &Trace, params: &Params, temperature: f64) -> Result<Vec<f64>> {
    let s = soft(temperature)?;
    let prog = compile(f, trace.names(), params)?;
    Ok(eval_nodes(&prog, &columns(trace), trace.len(), s)?.pop().unwrap_or_default())
}

/// Smooth robustness at time `at` and its gradient with respect to every trace sample,
/// as `grad[column][k]` in the trace's column order.
pub fn smooth_gradient(
    f: &Formula,
    trace: &Trace,
    params: &Params,
    temperature: f64,
    at: usize,
) -> Result<(f64, Vec<Vec<f64>>)> {
    let s = soft(temperature)?;
    let n = trace.len();
    if at >= n {
        return Err(Error::TimeIndex { index: at, len: n });
    }
    let prog = compile(f, trace.names(), params)?;
    let cols = columns(trace);
    let vals = eval_nodes(&prog, &cols, n, s)?;
    let mut adj = vec![vec![0.0; n]; prog.ops.len()];
    let root = prog.root();
    adj[root][at] = 1.0;
    let mut grad = vec![vec![0.0; n]; prog.columns];
    for node in (0..prog.ops.len()).rev() {
        let ad = core::mem::take(&mut adj[node]);
        for k in (0..n).filter(|&k| ad[k] != 0.0) {
            let g = ad[k];
            let out = vals[node][k];
            match &prog.ops[node] {
                Op::True | Op::False => {}
                Op::Pred { lhs, rhs, flip, .. } => {
                    let s = if *flip { -g } else { g };
                    lhs.add_gradient(s, k, &mut grad);
                    rhs.add_gradient(-s, k, &mut grad);
                }
                Op::Not(c) => adj[*c][k] -= g,
                Op::And(x, y) | Op::Or(x, y) => {
                    let sign = if matches!(prog.ops[node], Op::And(..)) { 1.0 } else { -1.0 };
                    adj[*x][k] += g * s.weight(vals[*x][k], out, sign);
                    adj[*y][k] += g * s.weight(vals[*y][k], out, sign);
                }
                Op::Implies(x, y) => {
                    adj[*x][k] -= g * s.weight(-vals[*x][k], out, -1.0);
                    adj[*y][k] += g * s.weight(vals[*y][k], out, -1.0);
                }
                Op::Always(a, b, c) | Op::Eventually(a, b, c) => {
                    let sign = if matches!(prog.ops[node], Op::Always(..)) { 1.0 } else { -1.0 };
                    for j in window(k, *a, *b, n) {
                        adj[*c][j] += g * s.weight(vals[*c][j], out, sign);
                    }
                }
                Op::Until(a, b, x, y) => {
                    let (phi, psi) = (&vals[*x], &vals[*y]);
                    let (value, cs, ps) = until_at(s, phi, psi, k, *a, *b);
                    let w = window(k, *a, *b, n);
                    if w.is_empty() {
                        continue;
                    }
                    // chain[r] = soft min of φ over k..k+r (chain[0] = +∞); P_j = chain[j − k].
                    let mut acc = vec![0.0; w.end - k];
                    for (t, j) in w.clone().enumerate() {
                        let gc = g * s.weight(cs[t], value, -1.0);
                        adj[*y][j] += gc * s.weight(psi[j], cs[t], 1.0);
                        acc[j - k] += gc * s.weight(ps[t], cs[t], 1.0);
                    }
                    let mut chain = Vec::with_capacity(acc.len());
                    chain.push(f64::INFINITY);
                    for r in 1..acc.len() {
                        let prev = chain[r - 1];
                        chain.push(s.reduce([prev, phi[k + r - 1]].into_iter(), 1.0));
                    }
                    let mut carry = 0.0;
                    for r in (1..acc.len()).rev() {
                        carry += acc[r];
                        adj[*x][k + r - 1] += carry * s.weight(phi[k + r - 1], chain[r], 1.0);
                        carry *= s.weight(chain[r - 1], chain[r], 1.0);
                    }
                }
            }
        }
    }
    Ok((vals[root][at], grad))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temperatures_that_would_overflow_are_refused() {
        for t in [0.0, -1.0, 1e-309, 1e-301, 1e301, f64::INFINITY, f64::NAN] {
            assert!(matches!(soft(t), Err(Error::Temperature(_))), "{t}");
        }
        for t in [1e-300, 1e-3, 10.0, 1e300] {
            assert!(soft(t).is_ok(), "{t}");
        }
    }
}
