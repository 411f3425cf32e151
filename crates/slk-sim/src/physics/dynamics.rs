//! The cart-pole's continuous-time equations of motion and conserved quantities (docs/plant.md).

use crate::physics::params::CartPoleParams;
use crate::physics::rk4::VectorField;
use crate::physics::trig::sin_cos;

/// Cart-pole state `[p, v, θ, ω]`: position (m), velocity (m/s), angle from upright (rad), rate (rad/s).
pub type State = [f64; 4];

/// Time derivative of the state under horizontal force `u` (N).
pub fn derivative(pp: &CartPoleParams, x: &State, u: f64) -> State {
    Coefficients::new(pp).derivative(x, u)
}

/// The parameter products the equations of motion use, computed once per plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    m: f64,
    mc: f64,
    ml: f64,
    mg: f64,
    g: f64,
    inv_l: f64,
    bc: f64,
    bp_over_l: f64,
    bp_over_ml2: f64,
}

impl Coefficients {
    /// Precomputes the products of `pp`.
    pub fn new(pp: &CartPoleParams) -> Self {
        let (m, l) = (pp.pole_mass(), pp.length());
        Coefficients {
            m,
            mc: pp.cart_mass(),
            ml: m * l,
            mg: m * pp.gravity(),
            g: pp.gravity(),
            inv_l: 1.0 / l,
            bc: pp.cart_friction(),
            bp_over_l: pp.pivot_friction() / l,
            bp_over_ml2: pp.pivot_friction() / (m * l * l),
        }
    }

    /// Time derivative of the state under horizontal force `u` (N), docs/plant.md with friction:
    /// `a = (u − b_c v + m l ω² sin θ − m g sin θ cos θ + b_p ω cos θ / l) / (M + m sin² θ)`,
    /// `α = (g sin θ − a cos θ) / l − b_p ω / (m l²)`.
    #[inline(always)]
    pub fn derivative(&self, x: &State, u: f64) -> State {
        let [_, v, th, w] = *x;
        let (s, c) = sin_cos(th);
        let num = u - self.bc * v + self.ml * w * w * s - self.mg * s * c + self.bp_over_l * w * c;
        let a = num / (self.mc + self.m * s * s);
        let alpha = (self.g * s - a * c) * self.inv_l - self.bp_over_ml2 * w;
        [v, a, w, alpha]
    }
}

/// Total mechanical energy `½(M+m)v² + m l v ω cos θ + ½ m l² ω² + m g l cos θ` (J).
pub fn energy(pp: &CartPoleParams, x: &State) -> f64 {
    let (m, l, g) = (pp.pole_mass(), pp.length(), pp.gravity());
    let [_, v, th, w] = *x;
    0.5 * pp.total_mass() * v * v + m * l * v * w * th.cos() + 0.5 * m * l * l * w * w + m * g * l * th.cos()
}

/// Horizontal momentum `(M+m) v + m l ω cos θ` (kg·m/s).
pub fn momentum(pp: &CartPoleParams, x: &State) -> f64 {
    let [_, v, th, w] = *x;
    pp.total_mass() * v + pp.pole_mass() * pp.length() * w * th.cos()
}

/// Continuous-time Jacobians `(∂f/∂x, ∂f/∂u)` at an upright equilibrium (v = θ = ω = 0, u = 0).
pub fn upright_jacobian(pp: &CartPoleParams) -> ([[f64; 4]; 4], [f64; 4]) {
    let (m, mc, l, g) = (pp.pole_mass(), pp.cart_mass(), pp.length(), pp.gravity());
    let (bc, bp) = (pp.cart_friction(), pp.pivot_friction());
    // Cart acceleration row, then pole angular acceleration row (α = (gθ − a)/l − b_p ω /(m l²)).
    let da = [0.0, -bc / mc, -m * g / mc, bp / (l * mc)];
    let dalpha = [0.0, -da[1] / l, (g - da[2]) / l, -da[3] / l - bp / (m * l * l)];
    let a = [[0.0, 1.0, 0.0, 0.0], da, [0.0, 0.0, 0.0, 1.0], dalpha];
    let b = [0.0, 1.0 / mc, 0.0, -1.0 / (mc * l)];
    (a, b)
}

/// The cart-pole under a constant force: the vector field one zero-order-hold period integrates.
#[derive(Debug, Clone, Copy)]
pub struct Forced<'a> {
    /// The plant's coefficients.
    pub coefficients: &'a Coefficients,
    /// The held force (N).
    pub u: f64,
}

impl VectorField<4> for Forced<'_> {
    #[inline(always)]
    fn eval(&self, x: &State) -> State {
        self.coefficients.derivative(x, self.u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_jacobian(pp: &CartPoleParams, x0: &State) -> ([[f64; 4]; 4], [f64; 4]) {
        let h = 1e-6;
        let mut a = [[0.0; 4]; 4];
        for j in 0..4 {
            let (mut xp, mut xm) = (*x0, *x0);
            xp[j] += h;
            xm[j] -= h;
            let (fp, fm) = (derivative(pp, &xp, 0.0), derivative(pp, &xm, 0.0));
            for i in 0..4 {
                a[i][j] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
        let (fp, fm) = (derivative(pp, x0, h), derivative(pp, x0, -h));
        let b = core::array::from_fn(|i| (fp[i] - fm[i]) / (2.0 * h));
        (a, b)
    }

    #[test]
    fn upright_is_an_equilibrium_and_jacobian_matches_finite_differences() {
        for (bc, bp) in [(0.0, 0.0), (0.3, 0.05)] {
            let pp = CartPoleParams::new(3.0, 15.0, 0.6).unwrap().with_friction(bc, bp).unwrap();
            let x0 = [2.0, 0.0, 0.0, 0.0];
            assert_eq!(derivative(&pp, &x0, 0.0), [0.0; 4]);
            let (a, b) = upright_jacobian(&pp);
            let (fa, fb) = fd_jacobian(&pp, &x0);
            for i in 0..4 {
                assert!((b[i] - fb[i]).abs() < 1e-7, "B[{i}] {} vs {}", b[i], fb[i]);
                for j in 0..4 {
                    assert!((a[i][j] - fa[i][j]).abs() < 1e-6, "A[{i}][{j}] {} vs {}", a[i][j], fa[i][j]);
                }
            }
        }
    }

    #[test]
    fn pole_falls_away_from_upright_and_force_pushes_cart() {
        let pp = CartPoleParams::new(1.0, 5.0, 0.2).unwrap();
        let d = derivative(&pp, &[0.0, 0.0, 0.1, 0.0], 0.0);
        assert!(d[3] > 0.0, "gravity tips the pole further: α = {}", d[3]);
        let d = derivative(&pp, &[0.0, 0.0, 0.0, 0.0], 6.0);
        assert!((d[1] - 6.0 / 5.0).abs() < 1e-12);
    }
}
