//! Payload quantisation: how each transmitted value is coded and what it costs in bits.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check};

/// Coding of one payload value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Quantization {
    /// IEEE single precision, 32 bits (default).
    #[default]
    F32,
    /// IEEE half precision, 16 bits; magnitudes beyond 65504 saturate to it.
    F16,
    /// Uniform quantiser with `bits` bits over `[lo, hi]`, values clipped into the range.
    Uniform {
        /// Bits per value, 1..=32 (8 is the usual choice).
        bits: u8,
        /// Lowest representable value.
        lo: f64,
        /// Highest representable value.
        hi: f64,
    },
}

/// Largest finite IEEE half-precision value.
const F16_MAX: f64 = 65504.0;

impl Quantization {
    /// Checks the uniform range and bit count.
    pub fn validate(&self) -> Result<()> {
        if let Quantization::Uniform { bits, lo, hi } = *self {
            if !(1..=32).contains(&bits) {
                return Err(Error::InvalidParam {
                    field: "quantization.bits",
                    value: f64::from(bits),
                    reason: "must be in 1..=32",
                });
            }
            check("quantization.lo", lo, true, "must be finite")?;
            check("quantization.hi", hi, hi > lo, "must be finite and > lo")?;
            // The step (hi − lo) / levels must be a finite, positive number.
            check(
                "quantization.hi",
                hi,
                (hi - lo).is_finite(),
                "hi − lo must be finite (|hi|, |lo| ≲ 8.9e307)",
            )?;
        }
        Ok(())
    }

    /// Bits one value takes on the air.
    pub fn bits_per_value(&self) -> u32 {
        match *self {
            Quantization::F32 => 32,
            Quantization::F16 => 16,
            Quantization::Uniform { bits, .. } => u32::from(bits),
        }
    }

    /// The value the receiver decodes for `v` (non-finite values pass through unchanged; a
    /// finite value beyond a coding's range saturates at its largest value, so a finite value
    /// never arrives as an infinity).
    #[inline]
    pub fn apply(&self, v: f64) -> f64 {
        if !v.is_finite() {
            return v;
        }
        match *self {
            Quantization::F32 => f64::from((v.clamp(-F32_MAX, F32_MAX)) as f32),
            Quantization::F16 => round_to_f16(v),
            Quantization::Uniform { bits, lo, hi } => {
                let levels = ((1u64 << bits) - 1) as f64;
                let step = (hi - lo) / levels;
                let idx = ((v.clamp(lo, hi) - lo) / step).round().min(levels);
                lo + idx * step
            }
        }
    }

    /// Quantises a payload in place.
    pub fn apply_all(&self, values: &mut [f64]) {
        for v in values {
            *v = self.apply(*v);
        }
    }
}

/// The largest finite single-precision value.
const F32_MAX: f64 = f32::MAX as f64;

/// Rounds to the nearest IEEE half-precision value (ties to even), saturating at ±65504.
fn round_to_f16(v: f64) -> f64 {
    let a = v.abs();
    if a >= F16_MAX {
        return F16_MAX.copysign(v);
    }
    // Spacing of halves near `a`: 2^(e − 10) for normal e ≥ −14, 2^−24 for subnormals.
    let e = if a == 0.0 { -14 } else { (((a.to_bits() >> 52) & 0x7ff) as i32 - 1023).max(-14) };
    let quantum = 2f64.powi(e - 10);
    ((a / quantum).round_ties_even() * quantum).min(F16_MAX).copysign(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_values_beyond_a_codings_range_saturate_and_never_arrive_infinite() {
        for q in [Quantization::F32, Quantization::F16, Quantization::Uniform { bits: 8, lo: -1.0, hi: 1.0 }]
        {
            for v in [1e308, -1e308, f64::MAX, f64::MIN] {
                let d = q.apply(v);
                assert!(d.is_finite() && d.signum() == v.signum(), "{q:?}: {v} -> {d}");
            }
        }
        assert_eq!(Quantization::F32.apply(1e308), f64::from(f32::MAX));
        assert_eq!(Quantization::F32.apply(1.5), 1.5);
        assert!(Quantization::F32.apply(f64::NAN).is_nan());
    }

    #[test]
    fn f16_rounding_matches_ieee_half_points() {
        let q = Quantization::F16;
        assert_eq!(q.apply(1.0), 1.0);
        assert_eq!(q.apply(1.0 + 2f64.powi(-11)), 1.0, "tie to even");
        assert_eq!(q.apply(1.0 + 3.0 * 2f64.powi(-11)), 1.0 + 2.0 * 2f64.powi(-10), "tie to even, up");
        assert_eq!(q.apply(0.1), 0.0999755859375);
        assert_eq!(q.apply(-2049.0), -2048.0);
        assert_eq!(q.apply(1e9), 65504.0);
        assert_eq!(q.apply(2f64.powi(-24)), 2f64.powi(-24), "smallest subnormal");
        assert_eq!(q.apply(2f64.powi(-26)), 0.0);
        assert_eq!(q.bits_per_value(), 16);
    }

    #[test]
    fn uniform_error_is_at_most_half_a_step() {
        let q = Quantization::Uniform { bits: 8, lo: 0.0, hi: 1.0 };
        q.validate().unwrap();
        let step = 1.0 / 255.0;
        for i in 0..=1000 {
            let v = i as f64 / 1000.0;
            assert!((q.apply(v) - v).abs() <= 0.5 * step + 1e-15);
        }
        assert_eq!(q.apply(-3.0), 0.0);
        assert_eq!(q.apply(7.0), 1.0);
        assert_eq!(Quantization::F32.apply(0.1), f64::from(0.1f32));
        assert!(Quantization::Uniform { bits: 0, lo: 0.0, hi: 1.0 }.validate().is_err());
        assert!(Quantization::Uniform { bits: 8, lo: 1.0, hi: 1.0 }.validate().is_err());
        // A range too wide for a finite step is refused (it used to decode to NaN).
        let wide = Quantization::Uniform { bits: 8, lo: -1e308, hi: 1e308 };
        assert!(wide.validate().unwrap_err().to_string().contains("quantization.hi"));
        let ok = Quantization::Uniform { bits: 8, lo: -1e307, hi: 1e307 };
        ok.validate().unwrap();
        assert!(ok.apply(3.0e306).is_finite());
    }
}
