//! Sub-gradient of exact robustness with respect to every trace sample: the derivative flows
//! along the arg-min / arg-max path, to the first extreme or split evenly among ties.

use crate::ast::Formula;
use crate::compile::{Op, compile};
use crate::error::{Error, Result};
use crate::eval::{columns, eval_nodes};
use crate::trace::{Params, Trace};

/// What a sub-gradient does where several arguments attain the min or max.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Ties {
    /// All to the first (earliest time, left operand) (default).
    #[default]
    First,
    /// Split evenly among all tied arguments.
    Split,
}

/// Distributes `g` among the extreme candidates `(target node, time, sign, value)`.
fn distribute(adj: &mut [Vec<f64>], cands: &[(usize, usize, f64, f64)], want_min: bool, g: f64, ties: Ties) {
    let best =
        cands.iter().map(|c| c.3).fold(if want_min { f64::INFINITY } else { f64::NEG_INFINITY }, |m, v| {
            if want_min { m.min(v) } else { m.max(v) }
        });
    if !best.is_finite() {
        return;
    }
    let hits: Vec<&(usize, usize, f64, f64)> = cands.iter().filter(|c| c.3 == best).collect();
    match ties {
        Ties::First => {
            let (node, k, sign, _) = *hits[0];
            adj[node][k] += sign * g;
        }
        Ties::Split => {
            let share = g / hits.len() as f64;
            for &&(node, k, sign, _) in &hits {
                adj[node][k] += sign * share;
            }
        }
    }
}

/// Exact robustness at time `at` and its sub-gradient with respect to every trace sample,
/// as `grad[column][k]` in the trace's column order. Where the value is ±∞ the gradient is 0.
pub fn robustness_gradient(
    f: &Formula,
    trace: &Trace,
    params: &Params,
    at: usize,
    ties: Ties,
) -> Result<(f64, Vec<Vec<f64>>)> {
    let n = trace.len();
    if at >= n {
        return Err(Error::TimeIndex { index: at, len: n });
    }
    let prog = compile(f, trace.names(), params)?;
    let vals = eval_nodes(&prog, &columns(trace), n)?;
    let mut adj = vec![vec![0.0; n]; prog.ops.len()];
    let root = prog.root();
    adj[root][at] = 1.0;
    let mut grad = vec![vec![0.0; n]; prog.columns];
    let mut cands = Vec::new();
    for node in (0..prog.ops.len()).rev() {
        let ad = core::mem::take(&mut adj[node]);
        for k in (0..n).filter(|&k| ad[k] != 0.0) {
            let g = ad[k];
            if !vals[node][k].is_finite() {
                continue;
            }
            cands.clear();
            match &prog.ops[node] {
                Op::True | Op::False => {}
                Op::Pred { lhs, rhs, flip, .. } => {
                    let s = if *flip { -g } else { g };
                    lhs.add_gradient(s, k, &mut grad);
                    rhs.add_gradient(-s, k, &mut grad);
                }
                Op::Not(c) => adj[*c][k] -= g,
                Op::And(x, y) | Op::Or(x, y) => {
                    cands.extend([(*x, k, 1.0, vals[*x][k]), (*y, k, 1.0, vals[*y][k])]);
                    distribute(&mut adj, &cands, matches!(prog.ops[node], Op::And(..)), g, ties);
                }
                Op::Implies(x, y) => {
                    cands.extend([(*x, k, -1.0, -vals[*x][k]), (*y, k, 1.0, vals[*y][k])]);
                    distribute(&mut adj, &cands, false, g, ties);
                }
                Op::Always(a, b, c) | Op::Eventually(a, b, c) => {
                    let lo = k.saturating_add(*a).min(n);
                    let hi = k.saturating_add(*b).min(n - 1);
                    cands.extend((lo..=hi).filter(|_| lo < n).map(|j| (*c, j, 1.0, vals[*c][j])));
                    distribute(&mut adj, &cands, matches!(prog.ops[node], Op::Always(..)), g, ties);
                }
                Op::Until(a, b, x, y) => {
                    let (phi, psi) = (&vals[*x], &vals[*y]);
                    let lo = k.saturating_add(*a);
                    let hi = k.saturating_add(*b).min(n - 1);
                    // c_j = min(ψ_j, min φ over k..j); the value is the max of the c_j.
                    let mut cs = Vec::new();
                    let mut p = f64::INFINITY;
                    let mut i = k;
                    for j in lo..=hi {
                        while i < j {
                            p = p.min(phi[i]);
                            i += 1;
                        }
                        cs.push((j, psi[j].min(p)));
                    }
                    let best = vals[node][k];
                    let winners: Vec<usize> = cs.iter().filter(|c| c.1 == best).map(|c| c.0).collect();
                    let chosen: &[usize] = if ties == Ties::First { &winners[..1] } else { &winners };
                    let share = g / chosen.len() as f64;
                    for &j in chosen {
                        let mut inner = vec![(*y, j, 1.0, psi[j])];
                        inner.extend((k..j).map(|i| (*x, i, 1.0, phi[i])));
                        distribute(&mut adj, &inner, true, share, ties);
                    }
                }
            }
        }
    }
    Ok((vals[root][at], grad))
}
