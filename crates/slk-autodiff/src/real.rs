//! The scalar types the tape runs on: f32 for training, f64 for gradient checks.

use core::fmt::Debug;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A floating-point scalar.
pub trait Real:
    Copy
    + Default
    + PartialOrd
    + Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + Send
    + Sync
    + 'static
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// Conversion from f64 (rounding for f32).
    fn from_f64(v: f64) -> Self;
    /// Conversion to f64.
    fn to_f64(self) -> f64;
    /// e^self.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Whether finite.
    fn is_finite(self) -> bool;
    /// The logistic sigmoid 1 / (1 + e^−self) of the input clamped to [−30, 30].
    fn sigmoid(self) -> Self;
    /// The slice as f32 when `Self` is f32 (the type of the hand-vectorised kernels), else `None`.
    fn as_f32(s: &[Self]) -> Option<&[f32]>;
    /// [`Real::as_f32`] for a mutable slice.
    fn as_f32_mut(s: &mut [Self]) -> Option<&mut [f32]>;
}

macro_rules! real {
    ($t:ty, $sigmoid:ident, $as_f32:expr, $as_f32_mut:expr) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline(always)]
            fn sigmoid(self) -> Self {
                $sigmoid(self)
            }
            #[inline(always)]
            fn as_f32(s: &[Self]) -> Option<&[f32]> {
                $as_f32(s)
            }
            #[inline(always)]
            fn as_f32_mut(s: &mut [Self]) -> Option<&mut [f32]> {
                $as_f32_mut(s)
            }
        }
    };
}

real!(f32, sigmoid_f32, Some, Some);
real!(f64, sigmoid_f64, |_| None, |_| None);

/// [`Real::sigmoid`] in f32 from [`exp_f32`]: plain arithmetic, so it vectorises and every
/// build (SSE2, AVX2) gives the same bits.
#[inline(always)]
fn sigmoid_f32(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x.clamp(-30.0, 30.0)))
}

/// [`Real::sigmoid`] in f64 (gradient checks), through std's exp.
#[inline]
fn sigmoid_f64(x: f64) -> f64 {
    1.0 / (1.0 + (-x.clamp(-30.0, 30.0)).exp())
}

/// 1.5 · 2^23: added and subtracted, it rounds to an integer (and leaves it in the low bits).
pub(crate) const EXP_ROUND: f32 = 12_582_912.0;
/// ln 2 to 16 bits, so k · EXP_LN2_HI is exact for |k| < 2^8.
pub(crate) const EXP_LN2_HI: f32 = 0.693_145_75;
/// ln 2 − EXP_LN2_HI.
pub(crate) const EXP_LN2_LO: f32 = 1.428_606_8e-6;

/// e^x for |x| ≤ 30 (the sigmoid's clamped range), within 2 ulp: x = k ln 2 + r with k the
/// nearest integer (by the 1.5·2²³ rounding trick, which needs no rounding instruction),
/// ln 2 in two parts (Cody–Waite) so r is exact to working precision, e^r by its Taylor
/// polynomial of degree 7 on |r| ≤ ln 2 / 2 (Horner), times 2^k built in the exponent bits.
/// No fused multiply-add and no branch, so the compiler vectorises it and the result is the
/// same on every x86-64 core.
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    let shifted = x * core::f32::consts::LOG2_E + EXP_ROUND; // k sits in the low mantissa bits
    let k = shifted - EXP_ROUND;
    let r = (x - k * EXP_LN2_HI) - k * EXP_LN2_LO;
    let p = 1.0 / 5040.0;
    let p = p * r + 1.0 / 720.0;
    let p = p * r + 1.0 / 120.0;
    let p = p * r + 1.0 / 24.0;
    let p = p * r + 1.0 / 6.0;
    let p = p * r + 0.5;
    let p = p * r + 1.0;
    let p = p * r + 1.0;
    // 2^k from k's bits in `shifted` (0x4B40_0000 + k): integer operations only, so the
    // conversion needs no (saturating, branchy) float-to-int cast.
    p * f32::from_bits(shifted.to_bits().wrapping_sub(0x4B40_0000 - 127) << 23)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_f32_is_within_two_ulp_of_the_exponential_over_the_sigmoids_range() {
        let mut worst = 0.0f64;
        for i in 0..=600_000 {
            let x = -30.0 + 60.0 * i as f32 / 600_000.0;
            let want = f64::from(x).exp();
            let got = f64::from(exp_f32(x));
            // One ulp of f32 at `want` is 2^(e − 23).
            let ulp = 2f64.powi(want.log2().floor() as i32 - 23);
            worst = worst.max((got - want).abs() / ulp);
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        for x in [-30.0f32, -1e-8, 0.0, 1e-8, 30.0] {
            assert!((f64::from(exp_f32(x)) / f64::from(x).exp() - 1.0).abs() < 3e-7, "x = {x}");
        }
    }

    #[test]
    fn sigmoid_clamps_and_is_monotone() {
        assert_eq!(100f32.sigmoid(), 30f32.sigmoid());
        assert_eq!((-100f32).sigmoid(), (-30f32).sigmoid());
        assert!((-30f32).sigmoid() > 0.0, "no underflow to zero");
        assert_eq!(0f32.sigmoid(), 0.5);
        let mut last = 0.0f32;
        for i in 0..=6000 {
            let s = (-30.0 + i as f32 * 0.01).sigmoid();
            assert!(s >= last, "monotone at {i}");
            last = s;
        }
        assert!((0.7f64.sigmoid() - 1.0 / (1.0 + (-0.7f64).exp())).abs() < 1e-15);
    }
}
