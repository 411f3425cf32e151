//! Recursive-descent parser for the STL grammar of docs/stl.md.
//!
//! ```text
//! formula := or ('->' formula)?                    (implication, right-associative)
//! or      := and (('||' | 'or') and)*
//! and     := until (('&&' | 'and') until)*
//! until   := unary (('until' | 'U') bounds unary)*
//! unary   := ('!' | 'not') unary | ('always' | 'G') bounds unary
//!          | ('eventually' | 'F') bounds unary | 'true' | 'false' | '(' formula ')' | pred
//! pred    := expr ('<' | '<=' | '>' | '>=') expr
//! expr    := ['-'] term (('+' | '-') term)*
//! term    := (number | name) '*' atom | atom
//! atom    := number | name | 'x' '[' integer ']'
//! bounds  := '[' integer ',' integer ']'           (samples, a <= b)
//! ```
//! `G`, `F` and `U` are keywords only when a `[` follows, so they stay usable as signal names.

use crate::ast::{Atom, Cmp, Coef, Expr, Formula, Term};
use crate::error::{Error, Result};

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    Num(f64, bool), // value, written as an integer
    LParen,
    RParen,
    LBrack,
    RBrack,
    Comma,
    Bang,
    AndAnd,
    OrOr,
    Arrow,
    Cmp(Cmp),
    Plus,
    Minus,
    Star,
    End,
}

impl Tok {
    fn describe(&self) -> String {
        match self {
            Tok::Ident(s) => format!("`{s}`"),
            Tok::Num(v, _) => format!("number {v}"),
            Tok::End => "end of input".into(),
            Tok::LParen => "`(`".into(),
            Tok::RParen => "`)`".into(),
            Tok::LBrack => "`[`".into(),
            Tok::RBrack => "`]`".into(),
            Tok::Comma => "`,`".into(),
            Tok::Bang => "`!`".into(),
            Tok::AndAnd => "`&&`".into(),
            Tok::OrOr => "`||`".into(),
            Tok::Arrow => "`->`".into(),
            Tok::Cmp(c) => format!("`{}`", c.symbol()),
            Tok::Plus => "`+`".into(),
            Tok::Minus => "`-`".into(),
            Tok::Star => "`*`".into(),
        }
    }
}

/// The tokens of `text` with their byte offsets. (Over 80 lines on purpose: one arm per
/// token kind.)
fn lex(text: &str) -> Result<Vec<(usize, Tok)>> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        let start = i;
        let two = |s: &[u8]| b.get(i..i + 2) == Some(s);
        let tok = if c.is_ascii_alphabetic() || c == b'_' {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            out.push((start, Tok::Ident(text[start..i].to_string())));
            continue;
        } else if c.is_ascii_digit() {
            let mut integer = true;
            while i < b.len() && b[i].is_ascii_digit() {
                i += 1;
            }
            if i < b.len() && b[i] == b'.' {
                integer = false;
                i += 1;
                while i < b.len() && b[i].is_ascii_digit() {
                    i += 1;
                }
            }
            if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
                let mut j = i + 1;
                if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
                    j += 1;
                }
                if j < b.len() && b[j].is_ascii_digit() {
                    integer = false;
                    i = j;
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let v: f64 = text[start..i].parse().map_err(|_| Error::Parse {
                offset: start,
                expected: "a number",
                found: text[start..i].to_string(),
            })?;
            if !v.is_finite() {
                return Err(Error::Parse {
                    offset: start,
                    expected: "a finite number",
                    found: text[start..i].into(),
                });
            }
            out.push((start, Tok::Num(v, integer)));
            continue;
        } else if two(b"&&") {
            i += 2;
            Tok::AndAnd
        } else if two(b"||") {
            i += 2;
            Tok::OrOr
        } else if two(b"->") {
            i += 2;
            Tok::Arrow
        } else if two(b"<=") {
            i += 2;
            Tok::Cmp(Cmp::Le)
        } else if two(b">=") {
            i += 2;
            Tok::Cmp(Cmp::Ge)
        } else {
            i += 1;
            match c {
                b'(' => Tok::LParen,
                b')' => Tok::RParen,
                b'[' => Tok::LBrack,
                b']' => Tok::RBrack,
                b',' => Tok::Comma,
                b'!' => Tok::Bang,
                b'<' => Tok::Cmp(Cmp::Lt),
                b'>' => Tok::Cmp(Cmp::Gt),
                b'+' => Tok::Plus,
                b'-' => Tok::Minus,
                b'*' => Tok::Star,
                _ => {
                    let ch = text[start..].chars().next().unwrap_or('?');
                    return Err(Error::Parse {
                        offset: start,
                        expected: "a token",
                        found: format!("`{ch}`"),
                    });
                }
            }
        };
        out.push((start, tok));
    }
    out.push((text.len(), Tok::End));
    Ok(out)
}

struct Parser {
    toks: Vec<(usize, Tok)>,
    pos: usize,
    depth: usize,
}

fn is_kw(t: &Tok, words: &[&str]) -> bool {
    matches!(t, Tok::Ident(s) if words.contains(&s.as_str()))
}

impl Parser {
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].1
    }
    fn peek2(&self) -> &Tok {
        &self.toks[(self.pos + 1).min(self.toks.len() - 1)].1
    }
    fn offset(&self) -> usize {
        self.toks[self.pos].0
    }
    fn bump(&mut self) -> Tok {
        let t = self.toks[self.pos].1.clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }
    fn err<T>(&self, expected: &'static str) -> Result<T> {
        Err(Error::Parse { offset: self.offset(), expected, found: self.peek().describe() })
    }
    fn expect(&mut self, t: Tok, expected: &'static str) -> Result<()> {
        if *self.peek() == t {
            self.bump();
            Ok(())
        } else {
            self.err(expected)
        }
    }

    /// A keyword that may be spelled as a single letter only when `[` follows.
    fn at_temporal(&self, long: &str, short: &str) -> bool {
        match self.peek() {
            Tok::Ident(s) if s == long => true,
            Tok::Ident(s) if s == short => *self.peek2() == Tok::LBrack,
            _ => false,
        }
    }

    /// One level deeper in the parser's recursion (and in the tree); an error well before the
    /// stack could run out. The tree's own height is checked against [`MAX_DEPTH`] at the end.
    /// The canonical text of a tree of height h nests the parser up to 3h deep (an operator,
    /// the parenthesis around its operand, the formula inside), so the guard allows that: any
    /// formula that parses prints to text that parses back (found by the fuzzer at 2h).
    fn enter(&mut self) -> Result<()> {
        self.depth += 1;
        if self.depth > 3 * MAX_DEPTH + 8 {
            return Err(Error::TooDeep { offset: self.offset(), max: MAX_DEPTH });
        }
        Ok(())
    }

    fn formula(&mut self) -> Result<Formula> {
        self.enter()?;
        let lhs = self.or()?;
        let f = if *self.peek() == Tok::Arrow {
            self.bump();
            let rhs = self.formula()?;
            Formula::Implies(Box::new(lhs), Box::new(rhs))
        } else {
            lhs
        };
        self.depth -= 1;
        Ok(f)
    }

    /// A left-associated chain of binary operators: each link is one level deeper.
    fn chain(
        &mut self,
        at_op: fn(&Parser) -> bool,
        operand: fn(&mut Parser) -> Result<Formula>,
        join: fn(&mut Parser, Formula) -> Result<Formula>,
    ) -> Result<Formula> {
        let base = self.depth;
        let mut f = operand(self)?;
        while at_op(self) {
            self.enter()?;
            f = join(self, f)?;
        }
        self.depth = base;
        Ok(f)
    }

    fn or(&mut self) -> Result<Formula> {
        self.chain(
            |p| *p.peek() == Tok::OrOr || is_kw(p.peek(), &["or"]),
            Parser::and,
            |p, f| {
                p.bump();
                Ok(Formula::Or(Box::new(f), Box::new(p.and()?)))
            },
        )
    }

    fn and(&mut self) -> Result<Formula> {
        self.chain(
            |p| *p.peek() == Tok::AndAnd || is_kw(p.peek(), &["and"]),
            Parser::until,
            |p, f| {
                p.bump();
                Ok(Formula::And(Box::new(f), Box::new(p.until()?)))
            },
        )
    }

    fn until(&mut self) -> Result<Formula> {
        self.chain(
            |p| p.at_temporal("until", "U"),
            Parser::unary,
            |p, f| {
                p.bump();
                let (a, b) = p.bounds()?;
                Ok(Formula::Until(a, b, Box::new(f), Box::new(p.unary()?)))
            },
        )
    }

    fn bounds(&mut self) -> Result<(u64, u64)> {
        let at = self.offset();
        self.expect(Tok::LBrack, "`[` opening the time bounds")?;
        let a = self.integer()?;
        self.expect(Tok::Comma, "`,` between the bounds")?;
        let b = self.integer()?;
        self.expect(Tok::RBrack, "`]` closing the time bounds")?;
        if a > b {
            return Err(Error::Bounds { offset: at, a, b });
        }
        Ok((a, b))
    }

    fn integer(&mut self) -> Result<u64> {
        match *self.peek() {
            Tok::Num(v, true) if v <= 9.007_199_254_740_992e15 => {
                self.bump();
                Ok(v as u64)
            }
            _ => self.err("a non-negative integer bound (samples)"),
        }
    }

    fn unary(&mut self) -> Result<Formula> {
        self.enter()?;
        let f = self.unary_inner();
        self.depth -= 1;
        f
    }

    fn unary_inner(&mut self) -> Result<Formula> {
        let t = self.peek().clone();
        if t == Tok::Bang || is_kw(&t, &["not"]) {
            self.bump();
            return Ok(Formula::Not(Box::new(self.unary()?)));
        }
        if self.at_temporal("always", "G") {
            self.bump();
            let (a, b) = self.bounds()?;
            return Ok(Formula::Always(a, b, Box::new(self.unary()?)));
        }
        if self.at_temporal("eventually", "F") {
            self.bump();
            let (a, b) = self.bounds()?;
            return Ok(Formula::Eventually(a, b, Box::new(self.unary()?)));
        }
        if is_kw(&t, &["true"]) {
            self.bump();
            return Ok(Formula::True);
        }
        if is_kw(&t, &["false"]) {
            self.bump();
            return Ok(Formula::False);
        }
        if t == Tok::LParen {
            self.bump();
            let f = self.formula()?;
            self.expect(Tok::RParen, "`)`")?;
            return Ok(f);
        }
        self.predicate()
    }

    fn predicate(&mut self) -> Result<Formula> {
        let lhs = self.expr()?;
        let cmp = match *self.peek() {
            Tok::Cmp(c) => c,
            _ => return self.err("a comparison (<, <=, >, >=)"),
        };
        self.bump();
        let rhs = self.expr()?;
        Ok(Formula::Pred { lhs, cmp, rhs })
    }

    fn expr(&mut self) -> Result<Expr> {
        let mut negative = false;
        if *self.peek() == Tok::Minus {
            self.bump();
            negative = true;
        }
        let mut terms = vec![self.term(negative)?];
        loop {
            let negative = match self.peek() {
                Tok::Plus => false,
                Tok::Minus => true,
                _ => break,
            };
            self.bump();
            terms.push(self.term(negative)?);
        }
        Ok(Expr { terms })
    }

    fn term(&mut self, negative: bool) -> Result<Term> {
        let first = self.atom()?;
        if *self.peek() == Tok::Star {
            let coef = match first {
                Atom::Num(v) => Coef::Num(v),
                Atom::Name(n) => Coef::Param(n),
                Atom::Index(_) => {
                    return self.err("a linear term: the coefficient must be a number or parameter");
                }
            };
            self.bump();
            let atom = self.atom()?;
            return Ok(Term { negative, coef: Some(coef), atom });
        }
        Ok(Term { negative, coef: None, atom: first })
    }

    fn atom(&mut self) -> Result<Atom> {
        match self.peek().clone() {
            Tok::Num(v, _) => {
                self.bump();
                Ok(Atom::Num(v))
            }
            Tok::Ident(name) => {
                if is_kw(self.peek(), &["true", "false", "always", "eventually", "until", "and", "or", "not"])
                {
                    return self.err("a signal, parameter or number");
                }
                self.bump();
                if name == "x" && *self.peek() == Tok::LBrack {
                    self.bump();
                    let i = self.integer()?;
                    self.expect(Tok::RBrack, "`]` after the signal index")?;
                    return Ok(Atom::Index(i as usize));
                }
                Ok(Atom::Name(name))
            }
            _ => self.err("a signal, parameter or number"),
        }
    }
}

/// The deepest formula tree [`parse`] accepts (nesting of parentheses and unary operators
/// plus the links of each operator chain).
pub const MAX_DEPTH: usize = 500;

/// Parses a formula from its text form; deeper than [`MAX_DEPTH`] is an error.
pub fn parse(text: &str) -> Result<Formula> {
    let mut p = Parser { toks: lex(text)?, pos: 0, depth: 0 };
    let f = p.formula()?;
    if *p.peek() != Tok::End {
        return p.err("end of input (an operator or `)` is missing or extra)");
    }
    // A chain's first operand is parsed before its links are counted: check the tree itself.
    if f.depth() > MAX_DEPTH {
        return Err(Error::TooDeep { offset: 0, max: MAX_DEPTH });
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_rule_and_aliases() {
        let f = parse("always[151,251]((p >= 1.8) && (p <= 2.2))").unwrap();
        let g = parse("G[151, 251] (p >= 1.8 and p <= 2.2)").unwrap();
        assert_eq!(f, g);
        assert_eq!(f.horizon(), 251);
        assert_eq!(f.support(), (151, 251));
        assert_eq!(parse("F[2,3] (a > 0 && G[1,4] b > 0)").unwrap().support(), (2, 7));
        assert_eq!(parse("(a > 0) until[3,5] (G[1,2] b > 0)").unwrap().support(), (0, 7));
        assert_eq!(parse("F[0,3] x[2] > 0").unwrap(), parse("eventually[0,3] (x[2] > 0)").unwrap());
        assert_eq!(parse("a > 0 U[1,2] b > 0").unwrap(), parse("(a > 0) until[1,2] (b > 0)").unwrap());
        assert_eq!(parse("not p > 0 or q < 1").unwrap(), parse("(!(p > 0)) || (q < 1)").unwrap());
        // G and F are plain signal names when no bound follows.
        assert!(matches!(parse("G > F").unwrap(), Formula::Pred { .. }));
        // Precedence: -> lowest (right-assoc), then ||, &&, until, unary.
        let f = parse("a>0 -> b>0 -> c>0").unwrap();
        assert!(matches!(f, Formula::Implies(_, ref r) if matches!(**r, Formula::Implies(..))));
        let f = parse("a>0 || b>0 && c>0").unwrap();
        assert!(matches!(f, Formula::Or(..)));
        let f = parse("always[0,2] a>0 && b>0").unwrap();
        assert!(matches!(f, Formula::And(ref l, _) if matches!(**l, Formula::Always(..))));
    }

    #[test]
    fn expressions_and_parameters() {
        let f = parse("-2 * p + beta * v - 0.5 >= x[1] - beta").unwrap();
        let text = f.to_string();
        assert_eq!(text, "-2 * p + beta * v - 0.5 >= x[1] - beta");
        assert_eq!(parse(&text).unwrap(), f);
    }

    #[test]
    fn hostile_nesting_and_chains_are_errors_not_stack_overflows() {
        for text in [
            format!("{}x > 0{}", "(".repeat(5_400), ")".repeat(5_400)),
            format!("{}x > 0", "!".repeat(20_000)),
            format!("{}x > 0", "always[0,1] ".repeat(20_000)),
            vec!["x > 0"; 19_500].join(" && "),
            vec!["x > 0"; 19_500].join(" || "),
            vec!["x > 0"; 19_500].join(" until[0,1] "),
            format!("{}x > 0{}", "(x > 0 -> ".repeat(3_000), ")".repeat(3_000)),
            // The chain's first operand is deep, the links make the tree deeper than either.
            format!("{}x > 0 && {}", "!".repeat(300), vec!["x > 0"; 300].join(" && ")),
        ] {
            match parse(&text) {
                Err(Error::TooDeep { max, .. }) => assert_eq!(max, MAX_DEPTH),
                other => panic!("{}: {:?}", &text[..40], other.map(|f| f.depth())),
            }
        }
        // The limit is generous for real rules, and exact at the boundary for a chain.
        // Every tree at the limit prints to text that parses back (the canonical text puts
        // each operand in parentheses: a fuzzer-found input of 500 `!` did not).
        let leaf = || parse("x > 0").unwrap();
        type Grow = fn(Formula, Formula) -> Formula;
        let kinds: [Grow; 7] = [
            |f, _| Formula::Not(Box::new(f)),
            |f, _| Formula::Always(0, 1, Box::new(f)),
            |f, _| Formula::Eventually(0, 1, Box::new(f)),
            |f, l| Formula::And(Box::new(f), Box::new(l)),
            |f, l| Formula::Or(Box::new(l), Box::new(f)),
            |f, l| Formula::Implies(Box::new(f), Box::new(l)),
            |f, l| Formula::Until(0, 1, Box::new(l), Box::new(f)),
        ];
        for grow in kinds {
            let mut f = leaf();
            for _ in 1..MAX_DEPTH {
                f = grow(f, leaf());
            }
            assert_eq!(f.depth(), MAX_DEPTH);
            assert_eq!(parse(&f.to_string()).as_ref(), Ok(&f));
        }
        assert_eq!(parse(&format!("{}3>33", "!".repeat(450))).unwrap().to_string().matches('!').count(), 450);
        let ok = vec!["x > 0"; MAX_DEPTH].join(" && ");
        assert_eq!(parse(&ok).unwrap().depth(), MAX_DEPTH);
        assert!(parse(&vec!["x > 0"; MAX_DEPTH + 1].join(" && ")).is_err());
    }

    #[test]
    fn errors_name_offset_and_expectation() {
        let e = parse("always[5,3] p > 0").unwrap_err();
        assert_eq!(e, Error::Bounds { offset: 6, a: 5, b: 3 });
        let e = parse("p >").unwrap_err();
        assert!(
            matches!(e, Error::Parse { offset: 3, expected: "a signal, parameter or number", .. }),
            "{e}"
        );
        let e = parse("(p > 0").unwrap_err();
        assert!(matches!(e, Error::Parse { offset: 6, expected: "`)`", .. }), "{e}");
        let e = parse("p > 0 q").unwrap_err();
        assert!(matches!(e, Error::Parse { offset: 6, .. }), "{e}");
        let e = parse("always[0.5,2] p > 0").unwrap_err();
        assert!(matches!(e, Error::Parse { offset: 7, .. }), "{e}");
        let e = parse("p # 0").unwrap_err();
        assert!(matches!(e, Error::Parse { offset: 2, expected: "a token", .. }), "{e}");
        let e = parse("x[1] * p > 0").unwrap_err();
        assert!(matches!(e, Error::Parse { .. }));
        assert!(parse("").is_err());
        assert!(parse("p > 1e999").is_err());
        assert!(parse("always[0,1] p > 0 && é > 1").is_err());
    }
}
