//! The formula tree and its canonical text form (which the parser reads back unchanged).

use core::fmt;

/// Comparison of a predicate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cmp {
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `>=`
    Ge,
}

impl Cmp {
    /// The operator's text.
    pub fn symbol(self) -> &'static str {
        match self {
            Cmp::Lt => "<",
            Cmp::Le => "<=",
            Cmp::Gt => ">",
            Cmp::Ge => ">=",
        }
    }
}

/// A term of a linear expression.
#[derive(Debug, Clone, PartialEq)]
pub enum Atom {
    /// A number.
    Num(f64),
    /// A name: a trace signal, or a parameter bound at evaluation.
    Name(String),
    /// `x[i]`: column i of the trace.
    Index(usize),
}

/// A coefficient: a number or a parameter name.
#[derive(Debug, Clone, PartialEq)]
pub enum Coef {
    /// A number.
    Num(f64),
    /// A parameter.
    Param(String),
}

/// One signed term `± [coef *] atom`.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    /// Subtracted rather than added.
    pub negative: bool,
    /// Optional coefficient.
    pub coef: Option<Coef>,
    /// The atom.
    pub atom: Atom,
}

/// A linear expression: terms summed left to right (evaluation follows this order exactly).
#[derive(Debug, Clone, PartialEq)]
pub struct Expr {
    /// At least one term.
    pub terms: Vec<Term>,
}

/// A signal temporal logic formula; bounds are in samples, `a <= b`.
#[derive(Debug, Clone, PartialEq)]
pub enum Formula {
    /// Always satisfied: robustness +∞.
    True,
    /// Never satisfied: robustness −∞.
    False,
    /// `lhs cmp rhs`: robustness `lhs − rhs` for > and >=, `rhs − lhs` for < and <=.
    Pred {
        /// Left side.
        lhs: Expr,
        /// Comparison.
        cmp: Cmp,
        /// Right side.
        rhs: Expr,
    },
    /// Negation.
    Not(Box<Formula>),
    /// Conjunction (min).
    And(Box<Formula>, Box<Formula>),
    /// Disjunction (max).
    Or(Box<Formula>, Box<Formula>),
    /// Implication `¬φ ∨ ψ`.
    Implies(Box<Formula>, Box<Formula>),
    /// `always[a,b] φ`: min over k+a..=k+b.
    Always(u64, u64, Box<Formula>),
    /// `eventually[a,b] φ`: max over k+a..=k+b.
    Eventually(u64, u64, Box<Formula>),
    /// `φ until[a,b] ψ`: max over j in k+a..=k+b of min(ψ(j), min of φ over k..j).
    Until(u64, u64, Box<Formula>, Box<Formula>),
}

impl Formula {
    /// Height of the tree (1 for a leaf), computed without recursion.
    pub fn depth(&self) -> usize {
        let mut stack = vec![(self, 1usize)];
        let mut max = 0;
        while let Some((f, d)) = stack.pop() {
            max = max.max(d);
            match f {
                Formula::True | Formula::False | Formula::Pred { .. } => {}
                Formula::Not(g) | Formula::Always(_, _, g) | Formula::Eventually(_, _, g) => {
                    stack.push((g, d + 1))
                }
                Formula::And(g, h)
                | Formula::Or(g, h)
                | Formula::Implies(g, h)
                | Formula::Until(_, _, g, h) => {
                    stack.push((g, d + 1));
                    stack.push((h, d + 1));
                }
            }
        }
        max
    }

    /// The first and the last sample after k that the value at k can depend on: outside
    /// `k + first ..= k + last` no sample moves it (the last is [`Formula::horizon`]; for
    /// `until` the first is that of φ or of ψ from a, whichever is earlier).
    pub fn support(&self) -> (u64, u64) {
        match self {
            Formula::True | Formula::False | Formula::Pred { .. } => (0, 0),
            Formula::Not(f) => f.support(),
            Formula::And(a, b) | Formula::Or(a, b) | Formula::Implies(a, b) => {
                let ((a0, a1), (b0, b1)) = (a.support(), b.support());
                (a0.min(b0), a1.max(b1))
            }
            Formula::Always(a, b, f) | Formula::Eventually(a, b, f) => {
                let (f0, f1) = f.support();
                (a.saturating_add(f0), b.saturating_add(f1))
            }
            Formula::Until(a, b, f, g) => {
                let ((f0, f1), (g0, g1)) = (f.support(), g.support());
                (f0.min(a.saturating_add(g0)), b.saturating_add(f1.max(g1)))
            }
        }
    }

    /// Samples after k that the value at k depends on.
    pub fn horizon(&self) -> u64 {
        match self {
            Formula::True | Formula::False | Formula::Pred { .. } => 0,
            Formula::Not(f) => f.horizon(),
            Formula::And(a, b) | Formula::Or(a, b) | Formula::Implies(a, b) => a.horizon().max(b.horizon()),
            Formula::Always(_, b, f) | Formula::Eventually(_, b, f) => b.saturating_add(f.horizon()),
            Formula::Until(_, b, f, g) => b.saturating_add(f.horizon().max(g.horizon())),
        }
    }
}

fn fmt_num(v: f64, f: &mut fmt::Formatter<'_>) -> fmt::Result {
    // Rust prints the shortest decimal that parses back to the same f64.
    write!(f, "{v}")
}

impl fmt::Display for Atom {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Atom::Num(v) => fmt_num(*v, f),
            Atom::Name(n) => f.write_str(n),
            Atom::Index(i) => write!(f, "x[{i}]"),
        }
    }
}

impl fmt::Display for Expr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, t) in self.terms.iter().enumerate() {
            match (i, t.negative) {
                (0, true) => f.write_str("-")?,
                (0, false) => {}
                (_, true) => f.write_str(" - ")?,
                (_, false) => f.write_str(" + ")?,
            }
            match &t.coef {
                Some(Coef::Num(c)) => {
                    fmt_num(*c, f)?;
                    f.write_str(" * ")?;
                }
                Some(Coef::Param(p)) => write!(f, "{p} * ")?,
                None => {}
            }
            write!(f, "{}", t.atom)?;
        }
        Ok(())
    }
}

impl fmt::Display for Formula {
    /// Canonical text: every compound sub-formula in parentheses, so the parser reads it back
    /// to the same tree.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Formula::True => f.write_str("true"),
            Formula::False => f.write_str("false"),
            Formula::Pred { lhs, cmp, rhs } => write!(f, "{lhs} {} {rhs}", cmp.symbol()),
            Formula::Not(a) => write!(f, "!({a})"),
            Formula::And(a, b) => write!(f, "({a}) && ({b})"),
            Formula::Or(a, b) => write!(f, "({a}) || ({b})"),
            Formula::Implies(a, b) => write!(f, "({a}) -> ({b})"),
            Formula::Always(a, b, g) => write!(f, "always[{a},{b}] ({g})"),
            Formula::Eventually(a, b, g) => write!(f, "eventually[{a},{b}] ({g})"),
            Formula::Until(a, b, g, h) => write!(f, "({g}) until[{a},{b}] ({h})"),
        }
    }
}
