//! Exact quantitative robustness at every time index, O(n) per operator whatever the window.

use crate::ast::Formula;
use crate::compile::{BTerm, Lin, Op, Program, check_finite, compile};
#[cfg(doc)]
use crate::error::Error;
use crate::error::Result;
use crate::trace::{Params, Trace};
use crate::window::{sliding_blocks, until};

/// Evaluates the nodes in order, each taking over its children's buffers (each child has one
/// parent), so only the root's signal is left; the others come back empty. A predicate that
/// is not finite somewhere is an error naming it ([`Error::Overflow`]).
pub(crate) fn eval_root(prog: &Program, cols: &[&[f64]], n: usize) -> Result<Vec<Vec<f64>>> {
    let mut out: Vec<Vec<f64>> = Vec::with_capacity(prog.ops.len());
    let mut scratch = Vec::new();
    let take = |out: &mut Vec<Vec<f64>>, c: usize| core::mem::take(&mut out[c]);
    for op in &prog.ops {
        let v = match op {
            Op::True => vec![f64::INFINITY; n],
            Op::False => vec![f64::NEG_INFINITY; n],
            Op::Pred { lhs, rhs, flip, text } => pred_values(lhs, rhs, *flip, text, cols, n)?,
            Op::Not(c) => {
                let mut v = take(&mut out, *c);
                v.iter_mut().for_each(|x| *x = -*x);
                v
            }
            Op::And(x, y) | Op::Or(x, y) | Op::Implies(x, y) => {
                let mut v = take(&mut out, *x);
                let w = &out[*y];
                match op {
                    Op::And(..) => v.iter_mut().zip(w).for_each(|(a, b)| *a = a.min(*b)),
                    Op::Or(..) => v.iter_mut().zip(w).for_each(|(a, b)| *a = a.max(*b)),
                    _ => v.iter_mut().zip(w).for_each(|(a, b)| *a = (-*a).max(*b)),
                }
                out[*y] = Vec::new();
                v
            }
            Op::Always(a, b, c) => {
                let mut v = take(&mut out, *c);
                sliding_blocks(&mut v, *a, *b, true, &mut scratch);
                v
            }
            Op::Eventually(a, b, c) => {
                let mut v = take(&mut out, *c);
                sliding_blocks(&mut v, *a, *b, false, &mut scratch);
                v
            }
            Op::Until(a, b, x, y) => until(&out[*x], &out[*y], *a, *b),
        };
        out.push(v);
    }
    Ok(out)
}

/// A predicate's robustness `lhs − rhs` (`flip`: `rhs − lhs`) over `n` samples of `cols`; not
/// finite somewhere is [`Error::Overflow`] naming it (`text`).
pub(crate) fn pred_values(
    lhs: &Lin,
    rhs: &Lin,
    flip: bool,
    text: &str,
    cols: &[&[f64]],
    n: usize,
) -> Result<Vec<f64>> {
    let mut v = Vec::with_capacity(n);
    pred_values_into(lhs, rhs, flip, cols, 0, n, &mut v);
    check_finite(text, &v)?;
    Ok(v)
}

/// [`pred_values`] at the samples `lo..lo + len` into `out`, not checked: each sample's value
/// is the same operations on the same inputs as there.
pub(crate) fn pred_values_into(
    lhs: &Lin,
    rhs: &Lin,
    flip: bool,
    cols: &[&[f64]],
    lo: usize,
    len: usize,
    out: &mut Vec<f64>,
) {
    lhs.eval_into(cols, lo, len, out);
    match rhs.single() {
        // `l − t` with a one-term right side is the term subtracted in place.
        Some(t) if !flip && !t.negative => {
            let t = BTerm { negative: true, ..*t };
            t.accumulate(out, cols, lo);
        }
        _ => {
            let mut r = Vec::with_capacity(len);
            rhs.eval_into(cols, lo, len, &mut r);
            for (l, r) in out.iter_mut().zip(&r) {
                *l = if flip { r - *l } else { *l - r };
            }
        }
    }
}

pub(crate) fn columns(trace: &Trace) -> Vec<&[f64]> {
    (0..trace.names().len()).filter_map(|i| trace.column_at(i)).collect()
}

/// The robustness signal of `f` over `trace`: one value per time index (docs/stl.md semantics,
/// windows cut at the trace's end; an empty window gives +∞ for always, −∞ for eventually and
/// until).
pub fn robustness(f: &Formula, trace: &Trace, params: &Params) -> Result<Vec<f64>> {
    let prog = compile(f, trace.names(), params)?;
    let mut nodes = eval_root(&prog, &columns(trace), trace.len())?;
    Ok(nodes.pop().unwrap_or_default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parser::parse;

    #[test]
    fn an_overflowing_predicate_is_an_error_offline_online_and_smooth_alike() {
        // Finite samples whose predicate overflows at k = 1 (2 · 1.5e308 = inf, inf − inf = NaN
        // for the second): both evaluators refuse at the same sample instead of disagreeing.
        let t = Trace::new([("p", vec![1.0e300, 1.5e308, -1.0])]).unwrap();
        for text in ["2 * p > p", "always[0,2] (2 * p > 2 * p)", "p > -1e308"] {
            let f = parse(text).unwrap();
            let want = Err(crate::Error::Overflow {
                predicate: match &f {
                    Formula::Always(_, _, g) => g.to_string(),
                    g => g.to_string(),
                },
                index: 1,
            });
            assert_eq!(robustness(&f, &t, &Params::new()), want, "{text}");
            assert_eq!(
                crate::smooth_robustness(&f, &t, &Params::new(), 0.1).map(|_| ()),
                want.clone().map(|_: Vec<f64>| ())
            );
            let mut m = crate::Monitor::new(&f, &["p".to_string()], &Params::new()).unwrap();
            m.push(&[1.0e300]).unwrap();
            assert_eq!(m.push(&[1.5e308]).map(|_| ()), want.map(|_: Vec<f64>| ()), "{text}");
            m.push(&[-1.0]).unwrap(); // the refused sample left the monitor as it was
        }
        // Large but representable stays a value.
        let f = parse("2 * p > p").unwrap();
        assert_eq!(
            robustness(&f, &t, &Params::new()).err(),
            Some(crate::Error::Overflow { predicate: f.to_string(), index: 1 })
        );
        let ok = Trace::new([("p", vec![1.0e307])]).unwrap();
        assert_eq!(robustness(&f, &ok, &Params::new()).unwrap(), vec![1.0e307]);
    }

    #[test]
    fn paper_rule_on_a_hand_built_trace() {
        // p rises linearly 0.0, 0.01, …, 2.51 over k = 0..=251; the rule window is 151..=251.
        let p: Vec<f64> = (0..252).map(|k| k as f64 * 0.01).collect();
        let t = Trace::new([("p", p)]).unwrap();
        let f = parse("always[151,251]((p >= 1.8) && (p <= 2.2))").unwrap();
        let r = robustness(&f, &t, &Params::new()).unwrap();
        // At k = 0 the window holds p = 1.51..2.51: min over j of min(p − 1.8, 2.2 − p) is at
        // the ends: 1.51 − 1.8 = −0.29 and 2.2 − 2.51 = −0.31, so −0.31 (up to rounding).
        let want = (2.2f64 - 2.51f64).min(1.51 - 1.8);
        assert!((r[0] - want).abs() < 1e-12, "{} vs {want}", r[0]);
        assert!((r[0] + 0.31).abs() < 1e-12);
        // At k = 101 the window is cut to 252..: empty, so +∞.
        assert_eq!(r[101], f64::INFINITY);
        // A trace that sits at 2.0 over the window scores 0.2, the tolerance.
        let p: Vec<f64> = (0..252).map(|k| if k >= 151 { 2.0 } else { 0.0 }).collect();
        let r = robustness(&f, &Trace::new([("p", p)]).unwrap(), &Params::new()).unwrap();
        assert!((r[0] - 0.2).abs() < 1e-12, "{}", r[0]);
    }

    #[test]
    fn parametric_rule_and_binding_errors() {
        let f = parse("always[0,2](p >= beta - 0.2 && p <= beta + 0.2)").unwrap();
        let t = Trace::new([("p", vec![2.0, 2.1, 1.9, 2.0])]).unwrap();
        let r = robustness(&f, &t, &Params::new().with("beta", 2.0)).unwrap();
        assert!((r[0] - 0.1).abs() < 1e-12);
        use crate::error::Error;
        assert_eq!(robustness(&f, &t, &Params::new()), Err(Error::UnknownSignal("beta".into())));
        let g = parse("k * p > 0").unwrap();
        assert_eq!(robustness(&g, &t, &Params::new()), Err(Error::UnboundParam("k".into())));
        assert!(matches!(
            robustness(&f, &t, &Params::new().with("beta", f64::NAN)),
            Err(Error::NonFiniteParam { ref name, .. }) if name == "beta"
        ));
        assert_eq!(robustness(&f, &t, &Params::new().with("p", 1.0)), Err(Error::Ambiguous("p".into())));
        assert_eq!(
            robustness(&parse("x[3] > 0").unwrap(), &t, &Params::new()),
            Err(Error::UnknownSignal("x[3]".into()))
        );
    }
}
