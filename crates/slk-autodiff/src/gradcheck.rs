//! Central finite-difference gradient checks in f64, for every op and for whole losses.

use crate::{Tape, Var};

/// The worst entry of a gradient check.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Worst {
    /// `|g − fd| / max(|g| + |fd|, FLOOR)`.
    pub rel: f64,
    /// Which input.
    pub input: usize,
    /// Which entry of it.
    pub index: usize,
    /// The tape's gradient there.
    pub grad: f64,
    /// The central difference there.
    pub fd: f64,
}

/// Floor of the relative error's denominator: central differences of an O(1) function with
/// h = 1e-6 carry about 1e-10 of round-off, so entries smaller than this are judged by an
/// absolute error of `1e-6 · FLOOR` = 1e-10 instead.
pub const FLOOR: f64 = 1e-4;

/// Largest relative error `|g − fd| / max(|g| + |fd|, FLOOR)` between the tape's gradient of the
/// scalar `f(inputs)` and central differences of step `h`, over every input entry.
pub fn grad_check(
    inputs: &[(usize, usize, Vec<f64>)],
    h: f64,
    f: impl Fn(&mut Tape<f64>, &[Var]) -> Var,
) -> f64 {
    grad_check_worst(inputs, h, f).rel
}

/// [`grad_check`] with the location and values of the worst entry.
pub fn grad_check_worst(
    inputs: &[(usize, usize, Vec<f64>)],
    h: f64,
    f: impl Fn(&mut Tape<f64>, &[Var]) -> Var,
) -> Worst {
    let eval = |vals: &[Vec<f64>]| -> f64 {
        let mut t = Tape::new();
        let vars: Vec<Var> = inputs.iter().zip(vals).map(|((r, c, _), v)| t.leaf(*r, *c, v)).collect();
        let out = f(&mut t, &vars);
        t.value(out)[0]
    };
    let mut t = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|(r, c, v)| t.leaf(*r, *c, v)).collect();
    let out = f(&mut t, &vars);
    assert_eq!(t.shape(out), (1, 1), "grad_check needs a scalar output");
    t.backward(out);
    let mut vals: Vec<Vec<f64>> = inputs.iter().map(|(_, _, v)| v.clone()).collect();
    let mut worst = Worst::default();
    for (i, var) in vars.iter().enumerate() {
        let g = t.grad(*var).to_vec();
        for j in 0..vals[i].len() {
            let orig = vals[i][j];
            vals[i][j] = orig + h;
            let up = eval(&vals);
            vals[i][j] = orig - h;
            let down = eval(&vals);
            vals[i][j] = orig;
            let fd = (up - down) / (2.0 * h);
            let rel = (g[j] - fd).abs() / (g[j].abs() + fd.abs()).max(FLOOR);
            if rel > worst.rel {
                worst = Worst { rel, input: i, index: j, grad: g[j], fd };
            }
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Act;

    /// Deterministic values away from 0 (so ReLU has no kink within h).
    fn vals(n: usize, seed: u64) -> Vec<f64> {
        (0..n)
            .map(|i| {
                let x = ((i as u64 * 2654435761 + seed * 40503) % 1000) as f64 / 1000.0 - 0.5;
                if x.abs() < 0.05 { x + 0.1 } else { x }
            })
            .collect()
    }

    fn check(name: &str, inputs: &[(usize, usize, Vec<f64>)], f: impl Fn(&mut Tape<f64>, &[Var]) -> Var) {
        let err = grad_check(inputs, 1e-6, f);
        assert!(err < 1e-6, "{name}: relative error {err:e}");
    }

    /// Every operation of the tape against central differences. (Over 80 lines on purpose: one
    /// check per operation, listed in the tape's order.)
    #[test]
    fn every_op_matches_central_differences() {
        let a = (3, 4, vals(12, 1));
        let b = (4, 2, vals(8, 2));
        let c = (3, 4, vals(12, 3));
        let bias = (1, 4, vals(4, 4));
        // Each op is followed by a weighted sum so every output entry matters differently.
        let w = (3, 4, vals(12, 5));
        let wsum = |t: &mut Tape<f64>, x: Var, w: Var| {
            let p = t.mul(x, w);
            t.sum(p)
        };
        check("matmul", &[a.clone(), b.clone(), (3, 2, vals(6, 6))], |t, v| {
            let m = t.matmul(v[0], v[1]);
            wsum(t, m, v[2])
        });
        for act in [Act::Identity, Act::Relu, Act::Sigmoid] {
            check("dense", &[a.clone(), (4, 4, vals(16, 9)), bias.clone(), w.clone()], |t, v| {
                let m = t.dense(v[0], v[1], v[2], act);
                wsum(t, m, v[3])
            });
            // Narrow output, the usual hidden width 32: the register-accumulating kernels.
            check(
                "dense narrow 32",
                &[(2, 32, vals(64, 14)), (32, 4, vals(128, 15)), (1, 4, vals(4, 16)), (2, 4, vals(8, 17))],
                |t, v| {
                    let m = t.dense(v[0], v[1], v[2], act);
                    wsum(t, m, v[3])
                },
            );
            // Narrow output, wide input: the transposed backward kernels.
            check(
                "dense narrow",
                &[(3, 10, vals(30, 10)), (10, 2, vals(20, 11)), (1, 2, vals(2, 12)), (3, 2, vals(6, 13))],
                |t, v| {
                    let m = t.dense(v[0], v[1], v[2], act);
                    wsum(t, m, v[3])
                },
            );
        }
        check("add_bias", &[a.clone(), bias.clone(), w.clone()], |t, v| {
            let m = t.add_bias(v[0], v[1]);
            wsum(t, m, v[2])
        });
        check("relu", &[a.clone(), w.clone()], |t, v| {
            let m = t.relu(v[0]);
            wsum(t, m, v[1])
        });
        check("sigmoid", &[a.clone(), w.clone()], |t, v| {
            let m = t.sigmoid(v[0]);
            wsum(t, m, v[1])
        });
        check("add", &[a.clone(), c.clone(), w.clone()], |t, v| {
            let m = t.add(v[0], v[1]);
            wsum(t, m, v[2])
        });
        check("sub", &[a.clone(), c.clone(), w.clone()], |t, v| {
            let m = t.sub(v[0], v[1]);
            wsum(t, m, v[2])
        });
        check("mul", &[a.clone(), c.clone(), w.clone()], |t, v| {
            let m = t.mul(v[0], v[1]);
            wsum(t, m, v[2])
        });
        check("square", &[a.clone(), w.clone()], |t, v| {
            let m = t.square(v[0]);
            wsum(t, m, v[1])
        });
        check("scale", &[a.clone(), w.clone()], |t, v| {
            let m = t.scale(v[0], -2.5);
            wsum(t, m, v[1])
        });
        check("sum", std::slice::from_ref(&a), |t, v| {
            let s = t.square(v[0]);
            t.sum(s)
        });
        check("mean", std::slice::from_ref(&a), |t, v| {
            let s = t.square(v[0]);
            t.mean(s)
        });
        for tau in [0.5, 4.0] {
            check("softmin", &[a.clone(), (3, 1, vals(3, 7))], |t, v| {
                let m = t.softmin(v[0], tau);
                wsum(t, m, v[1])
            });
            check("softmax", &[a.clone(), (3, 1, vals(3, 8))], |t, v| {
                let m = t.softmax(v[0], tau);
                wsum(t, m, v[1])
            });
        }
        // An operand used twice.
        check("reuse", std::slice::from_ref(&a), |t, v| {
            let m = t.mul(v[0], v[0]);
            let s = t.add(m, v[0]);
            t.sum(s)
        });
    }

    #[test]
    fn soft_ops_tend_to_hard_ones_and_the_checker_catches_a_wrong_gradient() {
        let mut t = Tape::<f64>::new();
        let x = t.leaf(1, 3, &[0.3, -0.2, 0.9]);
        let s = t.softmin(x, 1e4);
        let m = t.softmax(x, 1e4);
        assert!((t.value(s)[0] + 0.2).abs() < 1e-3 && (t.value(m)[0] - 0.9).abs() < 1e-3);
        // A function whose tape gradient is wrong by construction: part of the dependence on
        // the input goes through a detached copy, which finite differences see and the tape
        // does not. The checker must report it.
        let err = grad_check(&[(1, 2, vec![0.4, 0.7])], 1e-6, |t, v| {
            let copy = t.value(v[0]).to_vec();
            let detached = t.leaf(1, 2, &copy);
            let p = t.mul(v[0], detached);
            t.sum(p)
        });
        assert!(err > 0.1, "a detached dependence must show: {err}");
    }
}
