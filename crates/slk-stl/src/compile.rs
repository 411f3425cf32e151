//! Binding a formula to a trace's columns and parameters: a flat program in post-order.

use crate::ast::{Atom, Cmp, Coef, Expr, Formula};
use crate::error::{Error, Result};
use crate::trace::Params;

/// Where a term's value comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Src {
    Const(f64),
    Col(usize),
}

/// One bound term: `± coef · src` (coef `None` means the bare value, not 1·value).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BTerm {
    pub negative: bool,
    pub coef: Option<f64>,
    pub src: Src,
}

impl BTerm {
    /// `acc[k] = acc[k] ± coef · value[lo + k]` (± by the term's sign) for every k.
    #[inline]
    pub fn accumulate(&self, acc: &mut [f64], cols: &[&[f64]], lo: usize) {
        let neg = self.negative;
        let op = |a: &mut f64, v: f64| *a = if neg { *a - v } else { *a + v };
        match (self.src, self.coef) {
            (Src::Const(c), coef) => {
                let v = coef.map_or(c, |k| k * c);
                acc.iter_mut().for_each(|a| op(a, v));
            }
            (Src::Col(i), None) => acc.iter_mut().zip(&cols[i][lo..]).for_each(|(a, &v)| op(a, v)),
            (Src::Col(i), Some(k)) => acc.iter_mut().zip(&cols[i][lo..]).for_each(|(a, &v)| op(a, k * v)),
        }
    }

    /// A bound on the term's magnitude at any sample, given each column's largest magnitude.
    fn bound(&self, col_max: &[f64]) -> f64 {
        let v = match self.src {
            Src::Const(c) => c.abs(),
            Src::Col(i) => col_max[i],
        };
        self.coef.map_or(v, |k| k.abs() * v)
    }
}

/// A bound linear expression, evaluated left to right.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Lin {
    pub terms: Vec<BTerm>,
}

impl Lin {
    /// Value at sample k (the same operations, in the same order, as the text says).
    #[inline]
    pub fn eval(&self, cols: &[&[f64]], k: usize) -> f64 {
        let term = |t: &BTerm| {
            let v = match t.src {
                Src::Const(c) => c,
                Src::Col(c) => cols[c][k],
            };
            match t.coef {
                Some(c) => c * v,
                None => v,
            }
        };
        let first = &self.terms[0];
        let mut acc = if first.negative { -term(first) } else { term(first) };
        for t in &self.terms[1..] {
            acc = if t.negative { acc - term(t) } else { acc + term(t) };
        }
        acc
    }

    /// Values at the samples `lo..lo + len` into `acc` (cleared first), the same operations in
    /// the same order as [`Lin::eval`], one term at a time over the whole range.
    pub fn eval_into(&self, cols: &[&[f64]], lo: usize, len: usize, acc: &mut Vec<f64>) {
        let first = &self.terms[0];
        acc.clear();
        let sign = |v: f64| if first.negative { -v } else { v };
        let range = lo..lo + len;
        match (first.src, first.coef) {
            (Src::Const(c), coef) => acc.resize(len, sign(coef.map_or(c, |k| k * c))),
            (Src::Col(i), None) => acc.extend(cols[i][range].iter().map(|&v| sign(v))),
            (Src::Col(i), Some(k)) => acc.extend(cols[i][range].iter().map(|&v| sign(k * v))),
        }
        for t in &self.terms[1..] {
            t.accumulate(acc, cols, lo);
        }
    }

    /// A bound on the expression's magnitude at any sample, given each column's largest
    /// magnitude (finite), before rounding: not finite, or NaN, when none can be given.
    pub fn bound(&self, col_max: &[f64]) -> f64 {
        self.terms.iter().map(|t| t.bound(col_max)).sum()
    }

    /// The single term of a one-term expression.
    pub fn single(&self) -> Option<&BTerm> {
        if self.terms.len() == 1 { Some(&self.terms[0]) } else { None }
    }

    /// Adds `scale · d(value)/d(column)` at sample k into `grad[column][k]` (the expression is
    /// linear, so the derivative is the signed coefficient of each column's terms).
    pub fn add_gradient(&self, scale: f64, k: usize, grad: &mut [Vec<f64>]) {
        for t in &self.terms {
            if let Src::Col(c) = t.src {
                let s = if t.negative { -1.0 } else { 1.0 };
                grad[c][k] += scale * s * t.coef.unwrap_or(1.0);
            }
        }
    }
}

/// The first sample of a predicate's values that is not finite, as the error naming it.
pub(crate) fn check_finite(text: &str, values: &[f64]) -> crate::error::Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(crate::error::Error::Overflow { predicate: text.to_string(), index }),
    }
}

/// One node of a bound formula; children are earlier nodes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Op {
    True,
    False,
    /// Robustness `lhs − rhs` (`flip`: `rhs − lhs`); `text` names it in errors.
    Pred {
        lhs: Lin,
        rhs: Lin,
        flip: bool,
        text: String,
    },
    Not(usize),
    And(usize, usize),
    Or(usize, usize),
    Implies(usize, usize),
    Always(usize, usize, usize),
    Eventually(usize, usize, usize),
    Until(usize, usize, usize, usize),
}

/// A formula bound to column positions and parameter values.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Program {
    pub ops: Vec<Op>,
    pub columns: usize,
}

impl Program {
    pub fn root(&self) -> usize {
        self.ops.len() - 1
    }
}

fn bound(b: u64) -> usize {
    usize::try_from(b).unwrap_or(usize::MAX)
}

/// Binds `f`: names resolve to a trace column (position in `columns`) or a parameter.
pub(crate) fn compile(f: &Formula, columns: &[String], params: &Params) -> Result<Program> {
    // Compiling recurses over the tree: a tree deeper than the parser accepts (built in code)
    // is refused rather than allowed to exhaust the stack.
    if f.depth() > crate::parser::MAX_DEPTH {
        return Err(crate::Error::TooDeep { offset: 0, max: crate::parser::MAX_DEPTH });
    }
    let mut ops = Vec::new();
    emit(f, columns, params, &mut ops)?;
    Ok(Program { ops, columns: columns.len() })
}

fn param(name: &str, params: &Params) -> Result<f64> {
    let v = params.get(name).ok_or_else(|| Error::UnboundParam(name.to_string()))?;
    if !v.is_finite() {
        return Err(Error::NonFiniteParam { name: name.to_string(), value: v });
    }
    Ok(v)
}

fn lin(e: &Expr, columns: &[String], params: &Params) -> Result<Lin> {
    let terms = e
        .terms
        .iter()
        .map(|t| {
            let coef = match &t.coef {
                None => None,
                Some(Coef::Num(c)) => Some(*c),
                Some(Coef::Param(p)) => Some(param(p, params)?),
            };
            let src = match &t.atom {
                Atom::Num(v) => Src::Const(*v),
                Atom::Index(i) => {
                    if *i >= columns.len() {
                        return Err(Error::UnknownSignal(format!("x[{i}]")));
                    }
                    Src::Col(*i)
                }
                Atom::Name(n) => match (columns.iter().position(|c| c == n), params.get(n)) {
                    (Some(_), Some(_)) => return Err(Error::Ambiguous(n.clone())),
                    (Some(c), None) => Src::Col(c),
                    (None, Some(_)) => Src::Const(param(n, params)?),
                    (None, None) => return Err(Error::UnknownSignal(n.clone())),
                },
            };
            Ok(crate::compile::BTerm { negative: t.negative, coef, src })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Lin { terms })
}

fn emit(f: &Formula, columns: &[String], params: &Params, ops: &mut Vec<Op>) -> Result<usize> {
    let op = match f {
        Formula::True => Op::True,
        Formula::False => Op::False,
        Formula::Pred { lhs, cmp, rhs } => Op::Pred {
            lhs: lin(lhs, columns, params)?,
            rhs: lin(rhs, columns, params)?,
            flip: matches!(cmp, Cmp::Lt | Cmp::Le),
            text: f.to_string(),
        },
        Formula::Not(g) => Op::Not(emit(g, columns, params, ops)?),
        Formula::And(a, b) => {
            let (x, y) = (emit(a, columns, params, ops)?, emit(b, columns, params, ops)?);
            Op::And(x, y)
        }
        Formula::Or(a, b) => {
            let (x, y) = (emit(a, columns, params, ops)?, emit(b, columns, params, ops)?);
            Op::Or(x, y)
        }
        Formula::Implies(a, b) => {
            let (x, y) = (emit(a, columns, params, ops)?, emit(b, columns, params, ops)?);
            Op::Implies(x, y)
        }
        Formula::Always(a, b, g) => Op::Always(bound(*a), bound(*b), emit(g, columns, params, ops)?),
        Formula::Eventually(a, b, g) => Op::Eventually(bound(*a), bound(*b), emit(g, columns, params, ops)?),
        Formula::Until(a, b, g, h) => {
            let (x, y) = (emit(g, columns, params, ops)?, emit(h, columns, params, ops)?);
            Op::Until(bound(*a), bound(*b), x, y)
        }
    };
    ops.push(op);
    Ok(ops.len() - 1)
}
