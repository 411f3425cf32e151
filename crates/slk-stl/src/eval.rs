//! Exact quantitative robustness at every time index, O(n) per operator whatever the window.

use crate::ast::Formula;
use crate::compile::{Op, Program, compile};
use crate::error::Result;
use crate::trace::{Params, Trace};
use crate::window::{sliding, until};

/// Robustness signals of every node of `prog` over `n` samples of `cols`.
pub(crate) fn eval_nodes(prog: &Program, cols: &[&[f64]], n: usize) -> Vec<Vec<f64>> {
    let mut out: Vec<Vec<f64>> = Vec::with_capacity(prog.ops.len());
    for op in &prog.ops {
        let v = match op {
            Op::True => vec![f64::INFINITY; n],
            Op::False => vec![f64::NEG_INFINITY; n],
            Op::Pred { lhs, rhs, flip } => (0..n)
                .map(|k| {
                    let (l, r) = (lhs.eval(cols, k), rhs.eval(cols, k));
                    if *flip { r - l } else { l - r }
                })
                .collect(),
            Op::Not(c) => out[*c].iter().map(|v| -v).collect(),
            Op::And(x, y) => out[*x].iter().zip(&out[*y]).map(|(a, b)| a.min(*b)).collect(),
            Op::Or(x, y) => out[*x].iter().zip(&out[*y]).map(|(a, b)| a.max(*b)).collect(),
            Op::Implies(x, y) => out[*x].iter().zip(&out[*y]).map(|(a, b)| (-a).max(*b)).collect(),
            Op::Always(a, b, c) => sliding(&out[*c], *a, *b, true),
            Op::Eventually(a, b, c) => sliding(&out[*c], *a, *b, false),
            Op::Until(a, b, x, y) => until(&out[*x], &out[*y], *a, *b),
        };
        out.push(v);
    }
    out
}

pub(crate) fn columns(trace: &Trace) -> Vec<&[f64]> {
    (0..trace.names().len()).filter_map(|i| trace.column_at(i)).collect()
}

/// The robustness signal of `f` over `trace`: one value per time index (SPEC §3 semantics,
/// windows cut at the trace's end; an empty window gives +∞ for always, −∞ for eventually and
/// until).
pub fn robustness(f: &Formula, trace: &Trace, params: &Params) -> Result<Vec<f64>> {
    let prog = compile(f, trace.names(), params)?;
    let mut nodes = eval_nodes(&prog, &columns(trace), trace.len());
    Ok(nodes.pop().unwrap_or_default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parser::parse;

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
        assert_eq!(robustness(&parse("x[3] > 0").unwrap(), &t, &Params::new()), Err(Error::UnknownSignal("x[3]".into())));
    }
}
