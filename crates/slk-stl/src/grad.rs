//! Sub-gradient of exact robustness with respect to every trace sample: the derivative flows
//! along the arg-min / arg-max path, to the first extreme or split evenly among ties.

use crate::ast::Formula;
use crate::compile::{Op, Program, check_finite, compile};
use crate::error::{Error, Result};
use crate::eval::{columns, pred_values_into};
use crate::trace::{Params, Trace};
use crate::window::{block_extreme, sliding_blocks, until};

/// What a sub-gradient does where several arguments attain the min or max.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Ties {
    /// All to the first (earliest time, left operand) (default).
    #[default]
    First,
    /// Split evenly among all tied arguments.
    Split,
}

/// The gradient buffers of the nodes and, per node, the entries of its buffer that were given
/// a share (in any order, maybe repeated).
struct Adjoints<'a> {
    adj: &'a mut [Vec<f64>],
    touched: &'a mut [Vec<usize>],
}

impl Adjoints<'_> {
    /// Adds `g` to entry `k` of `node`'s buffer.
    fn add(&mut self, node: usize, k: usize, g: f64) {
        self.adj[node][k] += g;
        self.touched[node].push(k);
    }
}

/// The min (`want_min`) or the max of `values`; ±∞ for none.
fn extreme(values: impl Iterator<Item = f64>, want_min: bool) -> f64 {
    values.fold(if want_min { f64::INFINITY } else { f64::NEG_INFINITY }, |m, v| {
        if want_min { m.min(v) } else { m.max(v) }
    })
}

/// Gives `g` to the first of `hits` `(node, entry, sign)`, or splits it evenly among them.
fn give(
    adj: &mut Adjoints<'_>,
    mut hits: impl Iterator<Item = (usize, usize, f64)> + Clone,
    g: f64,
    ties: Ties,
) {
    match ties {
        Ties::First => {
            if let Some((node, k, sign)) = hits.next() {
                adj.add(node, k, sign * g);
            }
        }
        Ties::Split => {
            let share = g / hits.clone().count() as f64;
            for (node, k, sign) in hits {
                adj.add(node, k, sign * share);
            }
        }
    }
}

/// Distributes `g` among the extreme candidates `(target node, sample of its buffer, sign,
/// value)`.
fn distribute(
    adj: &mut Adjoints<'_>,
    cands: &[(usize, usize, f64, f64)],
    want_min: bool,
    g: f64,
    ties: Ties,
) {
    let best = extreme(cands.iter().map(|c| c.3), want_min);
    if best.is_finite() {
        give(adj, cands.iter().filter(|c| c.3 == best).map(|&(node, k, sign, _)| (node, k, sign)), g, ties);
    }
}

/// [`distribute`] over the candidates `(node, first + i, 1, window[i])`.
fn distribute_window(
    adj: &mut Adjoints<'_>,
    node: usize,
    first: usize,
    window: &[f64],
    want_min: bool,
    g: f64,
    ties: Ties,
) {
    let best = extreme(window.iter().copied(), want_min);
    if best.is_finite() {
        let hits =
            window.iter().enumerate().filter(|(_, v)| **v == best).map(|(i, _)| (node, first + i, 1.0));
        give(adj, hits, g, ties);
    }
}

/// The first and last sample the windows `[k + a, k + b]` of `k` in `lo..lo + len` read in a
/// trace of `n` samples (windows cut at its end), or `None` when they read none.
fn window_span(lo: usize, len: usize, a: usize, b: usize, n: usize) -> Option<(usize, usize)> {
    let first = lo.saturating_add(a);
    let last = (lo + len).saturating_sub(1).saturating_add(b).min(n - 1);
    (len > 0 && first <= last).then_some((first, last))
}

/// A formula bound once to named columns and parameters for [`robustness_gradient`]'s
/// sub-gradient over many traces of those columns: its buffers are kept between calls, and
/// above the predicates each node is evaluated only at the samples the value at the asked time
/// reads ([`Formula::support`]; every sample under an `until`), predicates too where no
/// value can overflow.
#[derive(Debug, Clone)]
pub struct CompiledGradient {
    prog: Program,
    names: Vec<String>,
    has_until: bool,
    /// Per node: first sample and number of the samples its parent reads (its gradient's).
    ranges: Vec<(usize, usize)>,
    /// Per node: the sample its values start at.
    starts: Vec<usize>,
    vals: Vec<Vec<f64>>,
    adj: Vec<Vec<f64>>,
    /// Per node: the entries of `adj` given a share, to visit in order.
    touched: Vec<Vec<usize>>,
    /// Per column: the largest magnitude of the trace's samples.
    col_max: Vec<f64>,
    grad: Vec<Vec<f64>>,
    cands: Vec<(usize, usize, f64, f64)>,
    scratch: Vec<f64>,
}

impl CompiledGradient {
    /// Binds `f` to the columns `names` (the order [`CompiledGradient::gradient`] takes them
    /// in) and `params`; errors as [`robustness_gradient`]'s, and a name given twice.
    pub fn new<S: AsRef<str>>(f: &Formula, names: &[S], params: &Params) -> Result<CompiledGradient> {
        let mut owned: Vec<String> = Vec::with_capacity(names.len());
        for n in names {
            let n = n.as_ref();
            if owned.iter().any(|o| o == n) {
                return Err(Error::DuplicateColumn(n.to_string()));
            }
            owned.push(n.to_string());
        }
        let prog = compile(f, &owned, params)?;
        let has_until = prog.ops.iter().any(|op| matches!(op, Op::Until(..)));
        let m = prog.ops.len();
        Ok(CompiledGradient {
            prog,
            names: owned,
            has_until,
            ranges: vec![(0, 0); m],
            starts: vec![0; m],
            vals: vec![Vec::new(); m],
            adj: vec![Vec::new(); m],
            touched: vec![Vec::new(); m],
            col_max: Vec::new(),
            grad: Vec::new(),
            cands: Vec::new(),
            scratch: Vec::new(),
        })
    }

    /// Exact robustness at `at` of the columns `cols` (one per name, equal lengths, finite)
    /// and its sub-gradient as `grad[column][k]`: the values [`robustness_gradient`] gives.
    pub fn gradient(&mut self, cols: &[&[f64]], at: usize, ties: Ties) -> Result<(f64, &[Vec<f64>])> {
        if cols.len() != self.names.len() {
            return Err(Error::ColumnCount { got: cols.len(), expected: self.names.len() });
        }
        let n = cols.first().map_or(0, |c| c.len());
        for (name, c) in self.names.iter().zip(cols) {
            if c.len() != n {
                return Err(Error::TraceLength { column: name.clone(), len: c.len(), expected: n });
            }
            if let Some(index) = c.iter().position(|v| !v.is_finite()) {
                return Err(Error::TraceNonFinite { column: name.clone(), index });
            }
        }
        if at >= n {
            return Err(Error::TimeIndex { index: at, len: n });
        }
        self.col_max.clear();
        self.col_max.extend(cols.iter().map(|c| c.iter().fold(0.0, |m: f64, v| m.max(v.abs()))));
        self.bind_ranges(n, at);
        self.evaluate(cols, n)?;
        let value = self.backward(n, at, ties);
        Ok((value, &self.grad))
    }

    /// The samples each node is read at: the root's at `at`, each child's those its parent
    /// reads, every sample under an `until`. A node's values start at its first such sample
    /// (a predicate's are set when it is evaluated).
    fn bind_ranges(&mut self, n: usize, at: usize) {
        let root = self.prog.root();
        if self.has_until {
            self.ranges.fill((0, n));
            self.starts.fill(0);
            return;
        }
        self.ranges[root] = (at, 1);
        for node in (0..=root).rev() {
            let (lo, len) = self.ranges[node];
            self.starts[node] = lo;
            match self.prog.ops[node] {
                Op::True | Op::False | Op::Pred { .. } | Op::Until(..) => {}
                Op::Not(c) => self.ranges[c] = (lo, len),
                Op::And(x, y) | Op::Or(x, y) | Op::Implies(x, y) => {
                    self.ranges[x] = (lo, len);
                    self.ranges[y] = (lo, len);
                }
                Op::Always(a, b, c) | Op::Eventually(a, b, c) => {
                    self.ranges[c] = match window_span(lo, len, a, b, n) {
                        Some((first, last)) => (first, last - first + 1),
                        None => (lo.saturating_add(a).min(n), 0),
                    };
                }
            }
        }
    }

    /// Every node's robustness over its buffer's samples, children first.
    fn evaluate(&mut self, cols: &[&[f64]], n: usize) -> Result<()> {
        for node in 0..self.prog.ops.len() {
            let (lo, len) = self.ranges[node];
            let mut v = core::mem::take(&mut self.vals[node]);
            v.clear();
            let child = |vals: &[Vec<f64>], c: usize, k: usize| vals[c][k - self.starts[c]];
            match &self.prog.ops[node] {
                Op::True => v.resize(len, f64::INFINITY),
                Op::False => v.resize(len, f64::NEG_INFINITY),
                Op::Pred { lhs, rhs, flip, text } => {
                    // Where no sample's value can overflow only the samples read are computed;
                    // otherwise every sample, so an overflow anywhere is the error it is offline.
                    let safe = lhs.bound(&self.col_max) + rhs.bound(&self.col_max) <= f64::MAX / 2.0;
                    let (from, count) = if safe { (lo, len) } else { (0, n) };
                    pred_values_into(lhs, rhs, *flip, cols, from, count, &mut v);
                    if !safe {
                        check_finite(text, &v)?;
                    }
                    self.starts[node] = from;
                }
                Op::Not(c) => v.extend((lo..lo + len).map(|k| -child(&self.vals, *c, k))),
                Op::And(x, y) => {
                    v.extend((lo..lo + len).map(|k| child(&self.vals, *x, k).min(child(&self.vals, *y, k))))
                }
                Op::Or(x, y) => {
                    v.extend((lo..lo + len).map(|k| child(&self.vals, *x, k).max(child(&self.vals, *y, k))))
                }
                Op::Implies(x, y) => v.extend(
                    (lo..lo + len).map(|k| (-child(&self.vals, *x, k)).max(child(&self.vals, *y, k))),
                ),
                Op::Always(a, b, c) | Op::Eventually(a, b, c) => {
                    let is_min = matches!(self.prog.ops[node], Op::Always(..));
                    // The samples the windows of lo..lo+len read, then each window's extreme
                    // from its first sample on; windows past the end are empty.
                    if let Some((first, last)) = window_span(lo, len, *a, *b, n) {
                        let c0 = self.starts[*c];
                        let window = &self.vals[*c][first - c0..=last - c0];
                        if len == 1 {
                            // One window, over all of them.
                            v.push(block_extreme(window, is_min));
                        } else {
                            v.extend_from_slice(window);
                            sliding_blocks(&mut v, 0, b - a, is_min, &mut self.scratch);
                        }
                    }
                    v.resize(len, if is_min { f64::INFINITY } else { f64::NEG_INFINITY });
                }
                Op::Until(a, b, x, y) => v = until(&self.vals[*x], &self.vals[*y], *a, *b),
            }
            self.vals[node] = v;
        }
        Ok(())
    }

    /// The sub-gradient of the root's value at `at` into `self.grad`; returns the value. (Over
    /// 80 lines on purpose: one reverse sweep, an arm per node kind of the compiled formula.)
    fn backward(&mut self, n: usize, at: usize, ties: Ties) -> f64 {
        let root = self.prog.root();
        for ((adj, touched), &(_, len)) in self.adj.iter_mut().zip(&mut self.touched).zip(&self.ranges) {
            adj.clear();
            adj.resize(len, 0.0);
            touched.clear();
        }
        self.grad.resize_with(self.prog.columns, Vec::new);
        for g in &mut self.grad {
            g.clear();
            g.resize(n, 0.0);
        }
        self.adj[root][at - self.ranges[root].0] = 1.0;
        self.touched[root].push(at - self.ranges[root].0);
        let (vals, ranges, starts) = (&self.vals, &self.ranges, &self.starts);
        let mut adj = Adjoints { adj: &mut self.adj, touched: &mut self.touched };
        let cands = &mut self.cands;
        // Node c's gradient entry and value of sample k.
        let idx = |c: usize, k: usize| k - ranges[c].0;
        let val = |c: usize, k: usize| vals[c][k - starts[c]];
        for node in (0..=root).rev() {
            let lo = ranges[node].0;
            let ad = core::mem::take(&mut adj.adj[node]);
            // The entries given a share, in ascending order: those with a gradient among them.
            let mut hits = core::mem::take(&mut adj.touched[node]);
            hits.sort_unstable();
            hits.dedup();
            for (i, g) in hits.iter().map(|&i| (i, ad[i])).filter(|(_, g)| *g != 0.0) {
                let k = lo + i;
                if !val(node, k).is_finite() {
                    continue;
                }
                cands.clear();
                match &self.prog.ops[node] {
                    Op::True | Op::False => {}
                    Op::Pred { lhs, rhs, flip, .. } => {
                        let s = if *flip { -g } else { g };
                        lhs.add_gradient(s, k, &mut self.grad);
                        rhs.add_gradient(-s, k, &mut self.grad);
                    }
                    Op::Not(c) => adj.add(*c, idx(*c, k), -g),
                    Op::And(x, y) | Op::Or(x, y) => {
                        cands.extend([(*x, idx(*x, k), 1.0, val(*x, k)), (*y, idx(*y, k), 1.0, val(*y, k))]);
                        distribute(&mut adj, cands, matches!(self.prog.ops[node], Op::And(..)), g, ties);
                    }
                    Op::Implies(x, y) => {
                        cands
                            .extend([(*x, idx(*x, k), -1.0, -val(*x, k)), (*y, idx(*y, k), 1.0, val(*y, k))]);
                        distribute(&mut adj, cands, false, g, ties);
                    }
                    Op::Always(a, b, c) | Op::Eventually(a, b, c) => {
                        if let Some((first, last)) = window_span(k, 1, *a, *b, n) {
                            let window = &vals[*c][first - starts[*c]..=last - starts[*c]];
                            let want_min = matches!(self.prog.ops[node], Op::Always(..));
                            distribute_window(&mut adj, *c, idx(*c, first), window, want_min, g, ties);
                        }
                    }
                    // Under an `until` every buffer holds every sample: indices are samples.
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
            adj.adj[node] = ad;
            adj.touched[node] = hits;
        }
        val(root, at)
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
    let mut g = CompiledGradient::new(f, trace.names(), params)?;
    let (value, _) = g.gradient(&columns(trace), at, ties)?;
    Ok((value, core::mem::take(&mut g.grad)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parser::parse;

    #[test]
    fn predicates_are_computed_on_the_samples_read_only_where_no_value_can_overflow() {
        let f = parse("always[1,2](2 * a > b)").unwrap();
        let mut g = CompiledGradient::new(&f, &["a", "b"], &Params::new()).unwrap();
        let (a, b) = ([0.0, 1.0, 0.5, 0.0], [0.0, 0.25, 0.0, 0.0]);
        let (value, grad) = g.gradient(&[&a, &b], 0, Ties::First).unwrap();
        assert_eq!(value, 1.0);
        let grad = grad.to_vec();
        assert_eq!(grad, [vec![0.0, 0.0, 2.0, 0.0], vec![0.0, 0.0, -1.0, 0.0]]);
        // A large sample outside the windows: every sample is computed, the result the same.
        let large = [0.0, 1.0, 0.5, 5e307];
        let (value, large_grad) = g.gradient(&[&large, &b], 0, Ties::First).unwrap();
        assert_eq!((value, large_grad), (1.0, &grad[..]));
        let big = [0.0, 1.0, 0.5, 1e308];
        // One that overflows the predicate outside the windows is the error it is offline.
        let trace = crate::trace::Trace::new([("a", big.to_vec()), ("b", b.to_vec())]).unwrap();
        let offline = crate::eval::robustness(&f, &trace, &Params::new()).err();
        assert!(matches!(&offline, Some(Error::Overflow { index: 3, .. })), "{offline:?}");
        assert_eq!(g.gradient(&[&big, &b], 0, Ties::First).err(), offline);
        // Still usable after it.
        assert_eq!(g.gradient(&[&a, &b], 0, Ties::First).unwrap().0, 1.0);
    }

    #[test]
    fn bad_columns_and_times_are_errors_that_name_them() {
        let f = parse("always[1,3](a > b)").unwrap();
        assert_eq!(
            CompiledGradient::new(&f, &["a", "a"], &Params::new()).err(),
            Some(Error::DuplicateColumn("a".into()))
        );
        let mut g = CompiledGradient::new(&f, &["a", "b"], &Params::new()).unwrap();
        let (a, b) = ([1.0, 2.0, 3.0], [0.0, 0.5, 1.0]);
        assert_eq!(g.gradient(&[&a], 0, Ties::First).err(), Some(Error::ColumnCount { got: 1, expected: 2 }));
        assert_eq!(
            g.gradient(&[&a, &b[..2]], 0, Ties::First).err(),
            Some(Error::TraceLength { column: "b".into(), len: 2, expected: 3 })
        );
        let nan = [0.0, f64::NAN, 1.0];
        assert_eq!(
            g.gradient(&[&a, &nan], 0, Ties::First).err(),
            Some(Error::TraceNonFinite { column: "b".into(), index: 1 })
        );
        assert_eq!(g.gradient(&[&a, &b], 3, Ties::First).err(), Some(Error::TimeIndex { index: 3, len: 3 }));
        // Still usable after the errors: min over samples 1..=2 of a − b is 1.5, at sample 1.
        let (value, grad) = g.gradient(&[&a, &b], 0, Ties::First).unwrap();
        assert_eq!(value, 1.5);
        assert_eq!(grad, &[vec![0.0, 1.0, 0.0], vec![0.0, -1.0, 0.0]][..]);
    }
}
