//! A fast, portable `sin_cos` for the plant's hot path (same bits on every platform).

/// The first 33 bits of π/2: `k · PIO2_HI` is exact for |k| < 2^20 (its low 20 mantissa bits are zero).
const PIO2_HI: f64 = f64::from_bits(0x3FF9_21FB_5440_0000);
/// π/2 − PIO2_HI.
const PIO2_LO: f64 = f64::from_bits(0x3DD0_B461_1A62_6331);
/// Beyond this |x| the two-term reduction loses accuracy; fall back to the standard library.
const REDUCTION_LIMIT: f64 = 1.0e5;

/// `(sin x, cos x)` with absolute error below 1e-15 for |x| ≤ 1e5 (std beyond that and for NaN).
///
/// Cody–Waite reduction to r ∈ [−π/4, π/4], then Taylor polynomials to degree 15 / 16, whose
/// truncation error there is below 5e-17.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() <= core::f64::consts::FRAC_PI_4 {
        // Already reduced: the common case near upright skips the reduction's latency.
        return poly_sin_cos(x);
    }
    if x.is_nan() || x.abs() > REDUCTION_LIMIT {
        return x.sin_cos();
    }
    // Round to nearest by the 1.5·2^52 shift: `f64::round` is a library call on baseline x86-64.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let k = (x * core::f64::consts::FRAC_2_PI + SHIFT) - SHIFT;
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let (s, c) = poly_sin_cos(r);
    match (k as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// `(sin r, cos r)` for |r| ≤ π/4 (slightly beyond for rounding), by Taylor polynomials.
#[inline(always)]
fn poly_sin_cos(r: f64) -> (f64, f64) {
    let z = r * r;
    let z2 = z * z;
    let z4 = z2 * z2;
    // Taylor coefficients of sin r / r and cos r in z = r², evaluated by Estrin's scheme so the
    // dependency chain is short (the plant's RK4 stages are latency-bound).
    let sin_lo = (1.0 - z * (1.0 / 6.0)) + (1.0 / 120.0 - z * (1.0 / 5040.0)) * z2;
    let sin_hi = (1.0 / 362_880.0 - z * (1.0 / 39_916_800.0))
        + (1.0 / 6_227_020_800.0 - z * (1.0 / 1_307_674_368_000.0)) * z2;
    let s = r * (sin_lo + sin_hi * z4);
    let cos_lo = (1.0 - z * (1.0 / 2.0)) + (1.0 / 24.0 - z * (1.0 / 720.0)) * z2;
    let cos_hi = (1.0 / 40_320.0 - z * (1.0 / 3_628_800.0))
        + (1.0 / 479_001_600.0 - z * (1.0 / 87_178_291_200.0)) * z2;
    let c = cos_lo + (cos_hi + z4 * (1.0 / 20_922_789_888_000.0)) * z4;
    (s, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agrees_with_std_to_1e_15() {
        assert_eq!(PIO2_HI.to_bits() & 0xf_ffff, 0, "k · PIO2_HI must be exact");
        assert!((PIO2_HI + PIO2_LO - core::f64::consts::FRAC_PI_2).abs() < 1e-16);
        let mut worst: f64 = 0.0;
        let mut x = -200.0;
        while x < 200.0 {
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
            x += 0.000_731;
        }
        for x in [0.0, -0.0, 1e-300, core::f64::consts::FRAC_PI_4, 3.0 * core::f64::consts::FRAC_PI_4, 9.9e4]
        {
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 1e-15, "worst abs error {worst:e}");
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
        assert_eq!(sin_cos(1e7), 1e7f64.sin_cos());
    }
}
