//! Classic fourth-order Runge–Kutta step with the input held constant (zero-order hold).

/// A right-hand side `ẋ = f(x)`; closures are vector fields, and so is any type that wants
/// its evaluation inlined into the integrator.
pub trait VectorField<const N: usize> {
    /// The time derivative at `x`.
    fn eval(&self, x: &[f64; N]) -> [f64; N];
}

impl<const N: usize, F: Fn(&[f64; N]) -> [f64; N]> VectorField<N> for F {
    #[inline(always)]
    fn eval(&self, x: &[f64; N]) -> [f64; N] {
        self(x)
    }
}

/// One RK4 step of size `h` of `ẋ = f(x)`.
#[inline(always)]
pub fn rk4_step<const N: usize>(f: &impl VectorField<N>, x: &[f64; N], h: f64) -> [f64; N] {
    let axpy = |y: &[f64; N], a: f64, k: &[f64; N]| -> [f64; N] { core::array::from_fn(|i| y[i] + a * k[i]) };
    let k1 = f.eval(x);
    let k2 = f.eval(&axpy(x, 0.5 * h, &k1));
    let k3 = f.eval(&axpy(x, 0.5 * h, &k2));
    let k4 = f.eval(&axpy(x, h, &k3));
    core::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_on_cubic_and_fourth_order_on_exponential() {
        // ẋ = 3t² written autonomously as [t, x]: RK4 integrates polynomials of degree ≤ 4 exactly.
        let f = |y: &[f64; 2]| [1.0, 3.0 * y[0] * y[0]];
        let mut y = [0.0, 0.0];
        for _ in 0..10 {
            y = rk4_step(&f, &y, 0.1);
        }
        assert!((y[1] - 1.0).abs() < 1e-12);
        let err = |h: f64| {
            let n = (1.0 / h).round() as usize;
            let mut y = [1.0];
            for _ in 0..n {
                y = rk4_step(&|y: &[f64; 1]| [-2.0 * y[0]], &y, h);
            }
            (y[0] - (-2.0f64).exp()).abs()
        };
        let ratio = err(0.1) / err(0.05);
        assert!((12.0..20.0).contains(&ratio), "ratio {ratio}");
    }
}
