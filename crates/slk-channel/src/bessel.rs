//! Bessel function of the first kind of order zero, for Jakes' fading correlation J0(2π f_D Δt).

use core::f64::consts::{FRAC_PI_4, PI};

/// J0(x): power series below |x| = 16, Hankel's asymptotic expansion above (abs. error < 1e-9).
pub fn j0(x: f64) -> f64 {
    let x = x.abs();
    if x < 16.0 {
        // Σ (−x²/4)^k / (k!)², summed until the terms no longer matter.
        let y = -0.25 * x * x;
        let (mut term, mut sum) = (1.0f64, 1.0f64);
        let mut k = 1.0;
        // |J0| <= 1, so an absolute stopping rule is the right one; terms fall after k ≈ x/2.
        while term.abs() > 1e-18 && k < 200.0 {
            term *= y / (k * k);
            sum += term;
            k += 1.0;
        }
        sum
    } else {
        let z = 1.0 / (x * x);
        // Coefficients a_k = Π_{j≤k} (−(2j−1)²) / (k! 8^k) of the Hankel series for order 0.
        let p = 1.0
            - z * (9.0 / 128.0
                - z * (3675.0 / 32768.0
                    - z * (2_401_245.0 / 4_194_304.0 - z * 91_307_341_125.0 / 15_032_385_536.0)));
        let q =
            -1.0 / 8.0 + z * (75.0 / 1024.0 - z * (59535.0 / 262_144.0 - z * 405_810_405.0 / 234_881_024.0));
        let q = q / x;
        let phase = x - FRAC_PI_4;
        (2.0 / (PI * x)).sqrt() * (p * phase.cos() - q * phase.sin())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values_and_continuity() {
        assert_eq!(j0(0.0), 1.0);
        for (x, v) in [
            (1.0, 0.765_197_686_557_966_6),
            (5.0, -0.177_596_771_314_338_3),
            (10.0, -0.245_935_764_451_348_3),
            (2.404_825_557_695_773, 0.0),
        ] {
            assert!((j0(x) - v).abs() < 1e-10, "J0({x}) = {} vs {v}", j0(x));
            assert_eq!(j0(-x), j0(x));
        }
        // The two branches agree where they meet.
        assert!((j0(16.0 - 1e-12) - j0(16.0)).abs() < 1e-9);
        assert!((j0(20.0) - 0.167_024_664_340_583_1).abs() < 1e-9);
        assert!(j0(30.0).abs() < (2.0 / (PI * 30.0)).sqrt());
    }
}
