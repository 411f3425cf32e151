//! Property tests of slk-stl against an independent, naive O(n·w) oracle written from the
//! definitions (docs/stl.md), on random formulas (depth ≤ 4, every operator) and random traces.
//! The seed is fixed, so a run is reproducible; failures are saved in `proptest-regressions/`.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use slk_stl::{
    Atom, Cmp, Coef, CompiledGradient, Expr, Formula, Monitor, Params, Term, Ties, Trace, parse, robustness,
    robustness_gradient, smooth_gradient, smooth_robustness,
};

const SIGNALS: [&str; 2] = ["a", "b"];

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(20261212), ..Config::default() }
}

// ---- the oracle -------------------------------------------------------------------------

fn expr_value(e: &Expr, cols: &[Vec<f64>], k: usize) -> f64 {
    let term = |t: &Term| {
        let v = match &t.atom {
            Atom::Num(v) => *v,
            Atom::Name(n) => cols[SIGNALS.iter().position(|s| s == n).expect("known signal")][k],
            Atom::Index(i) => cols[*i][k],
        };
        match &t.coef {
            Some(Coef::Num(c)) => c * v,
            Some(Coef::Param(_)) => unreachable!("no parameters in generated formulas"),
            None => v,
        }
    };
    let mut acc = if e.terms[0].negative { -term(&e.terms[0]) } else { term(&e.terms[0]) };
    for t in &e.terms[1..] {
        acc = if t.negative { acc - term(t) } else { acc + term(t) };
    }
    acc
}

/// Robustness by the definition, at one time index (windows cut at n).
fn oracle(f: &Formula, cols: &[Vec<f64>], n: usize, k: usize) -> f64 {
    let win = |a: u64, b: u64| (k + a as usize)..=((k + b as usize).min(n - 1));
    match f {
        Formula::True => f64::INFINITY,
        Formula::False => f64::NEG_INFINITY,
        Formula::Pred { lhs, cmp, rhs } => {
            let (l, r) = (expr_value(lhs, cols, k), expr_value(rhs, cols, k));
            match cmp {
                Cmp::Gt | Cmp::Ge => l - r,
                Cmp::Lt | Cmp::Le => r - l,
            }
        }
        Formula::Not(g) => -oracle(g, cols, n, k),
        Formula::And(x, y) => oracle(x, cols, n, k).min(oracle(y, cols, n, k)),
        Formula::Or(x, y) => oracle(x, cols, n, k).max(oracle(y, cols, n, k)),
        Formula::Implies(x, y) => (-oracle(x, cols, n, k)).max(oracle(y, cols, n, k)),
        Formula::Always(a, b, g) => win(*a, *b).map(|j| oracle(g, cols, n, j)).fold(f64::INFINITY, f64::min),
        Formula::Eventually(a, b, g) => {
            win(*a, *b).map(|j| oracle(g, cols, n, j)).fold(f64::NEG_INFINITY, f64::max)
        }
        Formula::Until(a, b, x, y) => win(*a, *b)
            .map(|j| (k..j).map(|i| oracle(x, cols, n, i)).fold(oracle(y, cols, n, j), f64::min))
            .fold(f64::NEG_INFINITY, f64::max),
    }
}

/// Whether `f` holds an `until`.
fn has_until(f: &Formula) -> bool {
    match f {
        Formula::True | Formula::False | Formula::Pred { .. } => false,
        Formula::Not(x) | Formula::Always(_, _, x) | Formula::Eventually(_, _, x) => has_until(x),
        Formula::And(x, y) | Formula::Or(x, y) | Formula::Implies(x, y) => has_until(x) || has_until(y),
        Formula::Until(..) => true,
    }
}

/// `g ·` the derivative of an expression at sample k, added into `grad`.
fn expr_gradient(e: &Expr, g: f64, k: usize, grad: &mut [Vec<f64>]) {
    for t in &e.terms {
        let c = match &t.atom {
            Atom::Num(_) => continue,
            Atom::Name(n) => SIGNALS.iter().position(|s| s == n).expect("known signal"),
            Atom::Index(i) => *i,
        };
        let coef = match &t.coef {
            Some(Coef::Num(c)) => *c,
            Some(Coef::Param(_)) => unreachable!("no parameters in generated formulas"),
            None => 1.0,
        };
        grad[c][k] += g * if t.negative { -1.0 } else { 1.0 } * coef;
    }
}

/// `g ·` the exact sub-gradient of the robustness at k by the definition, every tie to the
/// first argument (left operand, earliest sample), added into `grad`; none where the value
/// is not finite. Not for `until`.
fn oracle_gradient(f: &Formula, cols: &[Vec<f64>], n: usize, k: usize, g: f64, grad: &mut [Vec<f64>]) {
    if !oracle(f, cols, n, k).is_finite() {
        return;
    }
    let win = |a: u64, b: u64| (k + a as usize)..=((k + b as usize).min(n - 1));
    let first_of = |cands: &[(usize, f64)], want_min: bool| {
        let best = cands.iter().map(|c| c.1).fold(
            if want_min { f64::INFINITY } else { f64::NEG_INFINITY },
            |m, v| {
                if want_min { m.min(v) } else { m.max(v) }
            },
        );
        cands.iter().position(|c| c.1 == best).expect("a finite extreme is attained")
    };
    match f {
        Formula::True | Formula::False => {}
        Formula::Pred { lhs, cmp, rhs } => {
            let s = if matches!(cmp, Cmp::Gt | Cmp::Ge) { g } else { -g };
            expr_gradient(lhs, s, k, grad);
            expr_gradient(rhs, -s, k, grad);
        }
        Formula::Not(x) => oracle_gradient(x, cols, n, k, -g, grad),
        Formula::And(x, y) | Formula::Or(x, y) => {
            let cands = [(0, oracle(x, cols, n, k)), (1, oracle(y, cols, n, k))];
            let pick = if first_of(&cands, matches!(f, Formula::And(..))) == 0 { x } else { y };
            oracle_gradient(pick, cols, n, k, g, grad);
        }
        Formula::Implies(x, y) => {
            let cands = [(0, -oracle(x, cols, n, k)), (1, oracle(y, cols, n, k))];
            match first_of(&cands, false) {
                0 => oracle_gradient(x, cols, n, k, -g, grad),
                _ => oracle_gradient(y, cols, n, k, g, grad),
            }
        }
        Formula::Always(a, b, x) | Formula::Eventually(a, b, x) => {
            let cands: Vec<(usize, f64)> = win(*a, *b).map(|j| (j, oracle(x, cols, n, j))).collect();
            let j = cands[first_of(&cands, matches!(f, Formula::Always(..)))].0;
            oracle_gradient(x, cols, n, j, g, grad);
        }
        Formula::Until(..) => unreachable!("the oracle's gradient is not written for until"),
    }
}

/// Boolean satisfaction by the definition.
fn sat(f: &Formula, cols: &[Vec<f64>], n: usize, k: usize) -> bool {
    let win = |a: u64, b: u64| (k + a as usize)..=((k + b as usize).min(n - 1));
    match f {
        Formula::True => true,
        Formula::False => false,
        Formula::Pred { lhs, cmp, rhs } => {
            let (l, r) = (expr_value(lhs, cols, k), expr_value(rhs, cols, k));
            match cmp {
                Cmp::Gt => l > r,
                Cmp::Ge => l >= r,
                Cmp::Lt => l < r,
                Cmp::Le => l <= r,
            }
        }
        Formula::Not(g) => !sat(g, cols, n, k),
        Formula::And(x, y) => sat(x, cols, n, k) && sat(y, cols, n, k),
        Formula::Or(x, y) => sat(x, cols, n, k) || sat(y, cols, n, k),
        Formula::Implies(x, y) => !sat(x, cols, n, k) || sat(y, cols, n, k),
        Formula::Always(a, b, g) => win(*a, *b).all(|j| sat(g, cols, n, j)),
        Formula::Eventually(a, b, g) => win(*a, *b).any(|j| sat(g, cols, n, j)),
        Formula::Until(a, b, x, y) => {
            win(*a, *b).any(|j| sat(y, cols, n, j) && (k..j).all(|i| sat(x, cols, n, i)))
        }
    }
}

/// Equal bits, with +0 and −0 taken as equal (min/max may return either for a tie of zeros).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a == 0.0 && b == 0.0)
}

// ---- strategies -------------------------------------------------------------------------

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![(0i32..6).prop_map(|v| v as f64 * 0.5), 0.0f64..3.0]
}

fn expr() -> impl Strategy<Value = Expr> {
    let atom = prop_oneof![
        3 => (0usize..2).prop_map(|i| Atom::Name(SIGNALS[i].to_string())),
        1 => (0usize..2).prop_map(Atom::Index),
        1 => number().prop_map(Atom::Num),
    ];
    let term = (any::<bool>(), proptest::option::weighted(0.3, number().prop_map(Coef::Num)), atom)
        .prop_map(|(negative, coef, atom)| Term { negative, coef, atom });
    proptest::collection::vec(term, 1..3).prop_map(|terms| Expr { terms })
}

fn formula() -> impl Strategy<Value = Formula> {
    let cmp = prop_oneof![Just(Cmp::Lt), Just(Cmp::Le), Just(Cmp::Gt), Just(Cmp::Ge)];
    let leaf = prop_oneof![
        8 => (expr(), cmp, expr()).prop_map(|(lhs, cmp, rhs)| Formula::Pred { lhs, cmp, rhs }),
        1 => Just(Formula::True),
        1 => Just(Formula::False),
    ];
    let bounds = (0u64..6, 0u64..6).prop_map(|(a, w)| (a, a + w));
    leaf.prop_recursive(3, 24, 2, move |inner| {
        prop_oneof![
            inner.clone().prop_map(|f| Formula::Not(Box::new(f))),
            (inner.clone(), inner.clone()).prop_map(|(f, g)| Formula::And(Box::new(f), Box::new(g))),
            (inner.clone(), inner.clone()).prop_map(|(f, g)| Formula::Or(Box::new(f), Box::new(g))),
            (inner.clone(), inner.clone()).prop_map(|(f, g)| Formula::Implies(Box::new(f), Box::new(g))),
            (bounds.clone(), inner.clone()).prop_map(|((a, b), f)| Formula::Always(a, b, Box::new(f))),
            (bounds.clone(), inner.clone()).prop_map(|((a, b), f)| Formula::Eventually(a, b, Box::new(f))),
            (bounds.clone(), inner.clone(), inner.clone()).prop_map(|((a, b), f, g)| Formula::Until(
                a,
                b,
                Box::new(f),
                Box::new(g)
            )),
        ]
    })
}

/// Traces with many ties (values on a half-grid) or continuous values.
fn trace(tied: bool) -> impl Strategy<Value = Vec<Vec<f64>>> {
    (1usize..60).prop_flat_map(move |n| {
        let v: BoxedStrategy<f64> =
            if tied { (-4i32..5).prop_map(|v| v as f64 * 0.5).boxed() } else { (-3.0f64..3.0).boxed() };
        proptest::collection::vec(proptest::collection::vec(v, n), 2)
    })
}

fn to_trace(cols: &[Vec<f64>]) -> Trace {
    Trace::new(SIGNALS.iter().zip(cols).map(|(n, c)| (*n, c.clone()))).unwrap()
}

// ---- properties -------------------------------------------------------------------------

proptest! {
    #![proptest_config(config(20_000))]

    /// The long one, run by CI: O(n) evaluation equals the oracle bit for bit, everywhere.
    #[test]
    fn fast_evaluator_equals_the_naive_oracle(f in formula(), cols in prop_oneof![trace(true), trace(false)]) {
        prop_assume!(f.depth() <= 4);
        let n = cols[0].len();
        let fast = robustness(&f, &to_trace(&cols), &Params::new()).unwrap();
        for k in 0..n {
            let want = oracle(&f, &cols, n, k);
            prop_assert!(same(fast[k], want), "k = {}: fast {} vs oracle {} for {}", k, fast[k], want, f);
        }
    }
}

proptest! {
    #![proptest_config(config(500))]

    #[test]
    fn printing_then_parsing_gives_the_same_formula(f in formula()) {
        let text = f.to_string();
        let back = parse(&text).unwrap();
        prop_assert_eq!(back, f, "{}", text);
    }

    #[test]
    fn sign_of_robustness_agrees_with_satisfaction(f in formula(), cols in trace(true)) {
        let n = cols[0].len();
        let r = robustness(&f, &to_trace(&cols), &Params::new()).unwrap();
        for k in 0..n {
            if r[k] != 0.0 {
                prop_assert_eq!(r[k] > 0.0, sat(&f, &cols, n, k), "k = {}, rho = {}, {}", k, r[k], f);
            }
        }
    }

    #[test]
    fn smooth_tends_to_exact_as_temperature_grows(f in formula(), cols in trace(false)) {
        let t = to_trace(&cols);
        let exact = robustness(&f, &t, &Params::new()).unwrap();
        let coarse = smooth_robustness(&f, &t, &Params::new(), 10.0).unwrap();
        let fine = smooth_robustness(&f, &t, &Params::new(), 1e6).unwrap();
        for k in 0..exact.len() {
            if exact[k].is_finite() {
                let (ec, ef) = ((coarse[k] - exact[k]).abs(), (fine[k] - exact[k]).abs());
                prop_assert!(ef <= 1e-3, "k = {}: |smooth(1e6) - exact| = {} for {}", k, ef, f);
                prop_assert!(ef <= ec + 1e-12, "k = {}: error grew {} -> {} for {}", k, ec, ef, f);
            } else {
                prop_assert_eq!(fine[k], exact[k]);
            }
        }
    }

    #[test]
    fn smooth_gradient_matches_central_differences(f in formula(), cols in trace(false), pick in any::<u64>()) {
        let n = cols[0].len();
        let tau = 3.0;
        let (value, grad) = smooth_gradient(&f, &to_trace(&cols), &Params::new(), tau, 0).unwrap();
        prop_assume!(value.is_finite());
        let h = 1e-6;
        for probe in 0..4u64 {
            let c = ((pick >> (8 * probe)) % 2) as usize;
            let j = ((pick >> (8 * probe + 1)) as usize) % n;
            let at = |delta: f64| {
                let mut cs = cols.clone();
                cs[c][j] += delta;
                smooth_robustness(&f, &to_trace(&cs), &Params::new(), tau).unwrap()[0]
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            prop_assert!((fd - grad[c][j]).abs() <= 1e-5 * (1.0 + fd.abs()),
                "d/d{}[{}]: fd {} vs grad {} for {}", SIGNALS[c], j, fd, grad[c][j], f);
        }
    }

    #[test]
    fn exact_gradient_equals_the_definitions_sub_gradient(
        f in formula(), cols in prop_oneof![trace(true), trace(false)], pick in any::<u64>(),
    ) {
        // Ties (the half-grid traces hold many) go to the first argument in both.
        prop_assume!(!has_until(&f));
        let n = cols[0].len();
        let at = (pick as usize) % n;
        let (_, grad) = robustness_gradient(&f, &to_trace(&cols), &Params::new(), at, Ties::First).unwrap();
        let mut want = vec![vec![0.0; n]; 2];
        oracle_gradient(&f, &cols, n, at, 1.0, &mut want);
        for (c, (got, want)) in grad.iter().zip(&want).enumerate() {
            for (j, (got, want)) in got.iter().zip(want).enumerate() {
                // Sums of the same coefficients, maybe in another order.
                prop_assert!((got - want).abs() <= 1e-12 * (1.0 + want.abs()),
                    "d/d{}[{}] at {}: {} vs the definition's {} for {}", SIGNALS[c], j, at, got, want, f);
            }
        }
    }

    #[test]
    fn exact_gradient_is_the_arg_extreme_sample(f in formula(), cols in trace(false), pick in any::<u64>()) {
        // Continuous values: no ties, so robustness is locally linear and its finite
        // difference picks out the one sample that decides it.
        let n = cols[0].len();
        let t = (pick as usize) % n;
        let (value, grad) = robustness_gradient(&f, &to_trace(&cols), &Params::new(), t, Ties::First).unwrap();
        prop_assume!(value.is_finite());
        let h = 1e-7;
        for c in 0..2 {
            for j in 0..n {
                let at = |delta: f64| {
                    let mut cs = cols.clone();
                    cs[c][j] += delta;
                    robustness(&f, &to_trace(&cs), &Params::new()).unwrap()[t]
                };
                let fd = (at(h) - at(-h)) / (2.0 * h);
                prop_assert!((fd - grad[c][j]).abs() <= 1e-6 * (1.0 + fd.abs()),
                    "d/d{}[{}] at {}: fd {} vs grad {} for {}", SIGNALS[c], j, t, fd, grad[c][j], f);
            }
        }
    }

    #[test]
    fn a_compiled_gradient_reused_over_traces_gives_the_offline_value_and_a_gradient_on_the_support(
        f in formula(), traces in proptest::collection::vec(prop_oneof![trace(true), trace(false)], 3),
        pick in any::<u64>(), split in any::<bool>(),
    ) {
        let ties = if split { Ties::Split } else { Ties::First };
        let mut compiled = CompiledGradient::new(&f, &SIGNALS, &Params::new()).unwrap();
        for cols in &traces {
            let n = cols[0].len();
            let at = (pick as usize) % n;
            let offline = robustness(&f, &to_trace(cols), &Params::new()).unwrap();
            let refs: Vec<&[f64]> = cols.iter().map(|c| c.as_slice()).collect();
            let (value, grad) = compiled.gradient(&refs, at, ties).unwrap();
            prop_assert!(same(value, offline[at]), "at {}: {} vs offline {} for {}", at, value, offline[at], f);
            // A fresh binding gives the same bits: nothing of the last trace stays behind.
            let (fresh_value, fresh) = robustness_gradient(&f, &to_trace(cols), &Params::new(), at, ties).unwrap();
            prop_assert!(same(value, fresh_value));
            prop_assert_eq!(grad, &fresh[..]);
            let (first, last) = f.support();
            for c in grad {
                for (k, g) in c.iter().enumerate() {
                    let inside = k >= at + first as usize && k <= at.saturating_add(last as usize);
                    prop_assert!(inside || *g == 0.0, "gradient {} at {} outside the support of {} at {}", g, k, f, at);
                }
            }
        }
    }

    #[test]
    fn samples_outside_the_support_do_not_move_the_value(
        f in formula(), cols in prop_oneof![trace(true), trace(false)], shift in -5.0f64..5.0,
    ) {
        let n = cols[0].len();
        let (first, last) = f.support();
        prop_assert_eq!(last, f.horizon());
        let (first, last) = (first as usize, last as usize);
        let value = robustness(&f, &to_trace(&cols), &Params::new()).unwrap()[0];
        let mut moved = cols.clone();
        for c in moved.iter_mut() {
            for (j, v) in c.iter_mut().enumerate() {
                if j < first || j > last {
                    *v += shift;
                }
            }
        }
        let after = robustness(&f, &to_trace(&moved), &Params::new()).unwrap()[0];
        prop_assert!(same(value, after), "{} vs {} for {} (support {}..={}, n {})", value, after, f, first, last, n);
    }

    #[test]
    fn online_monitor_equals_offline(f in formula(), cols in prop_oneof![trace(true), trace(false)]) {
        let n = cols[0].len();
        let offline = robustness(&f, &to_trace(&cols), &Params::new()).unwrap();
        let mut m = Monitor::new(&f, &SIGNALS, &Params::new()).unwrap();
        let hor = f.horizon() as usize;
        for k in 0..n {
            m.push(&[cols[0][k], cols[1][k]]).unwrap();
            // Everything whose horizon has passed is final, and equals the offline value.
            let final_count = m.values().len();
            prop_assert_eq!(final_count, (k + 1).saturating_sub(hor), "after {} samples, horizon {}: {}", k + 1, hor, f);
            for (i, v) in m.values().iter().enumerate() {
                prop_assert!(same(*v, offline[i]), "early value {} at {}: {} vs {}", i, k, v, offline[i]);
            }
            if let Some((i, (lo, hi))) = m.pending() {
                prop_assert!(lo <= offline[i] && offline[i] <= hi,
                    "pending {} interval [{}, {}] misses {} for {}", i, lo, hi, offline[i], f);
            }
        }
        let all = m.finish();
        prop_assert_eq!(all.len(), n);
        for k in 0..n {
            prop_assert!(same(all[k], offline[k]), "k = {}: online {} vs offline {} for {}", k, all[k], offline[k], f);
        }
    }
}

#[test]
fn ties_split_evenly_when_asked() {
    let f = parse("always[0,3] a > 0").unwrap();
    let t = Trace::new([("a", vec![1.0, 0.5, 2.0, 0.5])]).unwrap();
    let (_, first) = robustness_gradient(&f, &t, &Params::new(), 0, Ties::First).unwrap();
    assert_eq!(first[0], vec![0.0, 1.0, 0.0, 0.0]);
    let (_, split) = robustness_gradient(&f, &t, &Params::new(), 0, Ties::Split).unwrap();
    assert_eq!(split[0], vec![0.0, 0.5, 0.0, 0.5]);
}
