//! The exponential of the encoder's sigmoid: 1 + e^y on the sigmoid's clamped range, in f32
//! only (a Cortex-M4F has no double-precision unit), without branches or a division.
//!
//! e^y = 2^m · 2^(j/32) · e^r with k = 32 m + j the integer nearest y · 32 / ln 2 and
//! |r| ≤ ln 2 / 64; e^r − 1 by its cubic Taylor polynomial (the quartic term is below
//! 6·10⁻¹⁰); 2^(j/32) from a table with its rounding error held beside it; 2^m by adding m to
//! the exponent's bits. Measured on every f32 in [−30, 30] against f64: 1 + e^y within
//! 1.53 ulp (1 + libm's `expf`: 1.35 ulp), correctly rounded on 98.0 % of them (95.3 %); the
//! sigmoid 1 / (1 + e^y) within 2.49 ulp (2.48), correctly rounded on 91.6 % (92.6 %). The
//! tests below check a sample.

/// 2^(j/32) for j = 0…31, rounded to f32 (bits).
const TABLE_HI: [u32; 32] = [
    0x3f80_0000,
    0x3f82_cd87,
    0x3f85_aac3,
    0x3f88_980f,
    0x3f8b_95c2,
    0x3f8e_a43a,
    0x3f91_c3d3,
    0x3f94_f4f0,
    0x3f98_37f0,
    0x3f9b_8d3a,
    0x3f9e_f532,
    0x3fa2_7043,
    0x3fa5_fed7,
    0x3fa9_a15b,
    0x3fad_583f,
    0x3fb1_23f6,
    0x3fb5_04f3,
    0x3fb8_fbaf,
    0x3fbd_08a4,
    0x3fc1_2c4d,
    0x3fc5_672a,
    0x3fc9_b9be,
    0x3fce_248c,
    0x3fd2_a81e,
    0x3fd7_44fd,
    0x3fdb_fbb8,
    0x3fe0_ccdf,
    0x3fe5_b907,
    0x3fea_c0c7,
    0x3fef_e4ba,
    0x3ff5_257d,
    0x3ffa_83b3,
];

/// (2^(j/32) − TABLE_HI[j]) / TABLE_HI[j], rounded to f32 (bits).
const TABLE_REL: [u32; 32] = [
    0x0000_0000,
    0xb34a_3a0a,
    0x3346_cb6a,
    0xb36e_d17e,
    0xb24e_0611,
    0xb351_7dd9,
    0x334b_2482,
    0xb315_86de,
    0x3309_2801,
    0xb2e6_f467,
    0x331b_85f2,
    0x3099_b6f1,
    0xb305_1aa8,
    0xb2e2_a0da,
    0xb200_6c56,
    0xb336_5942,
    0x3293_02ae,
    0x32c5_95dc,
    0xb302_e5a2,
    0xb28e_10a1,
    0x31b3_d0e5,
    0xb31a_472b,
    0x31d1_daf2,
    0xb305_bf64,
    0xb27c_e182,
    0xb2f2_6443,
    0xb1b4_b0da,
    0xb1da_8a8f,
    0xb1d2_90be,
    0xb2d5_b899,
    0x31b0_a147,
    0xb215_6afc,
];

/// 32 / ln 2.
const INV_STEP: f32 = f32::from_bits(0x4238_aa3b);
/// ln 2 / 32 to 13 bits, so k · STEP_HI is exact for |k| < 2^11.
const STEP_HI: f32 = f32::from_bits(0x3cb1_7000);
/// ln 2 / 32 − STEP_HI.
const STEP_LO: f32 = f32::from_bits(0x3585_fdf4);
/// 1.5 · 2^23: adding it rounds to the nearest integer, which its low bits then hold.
const ROUND: f32 = 12_582_912.0;

/// 1 + e^y for y in [−30, 30] (outside it, not defined: the caller clamps).
#[inline(always)]
pub(crate) fn one_plus_exp(y: f32) -> f32 {
    let shifted = y * INV_STEP + ROUND;
    let kf = shifted - ROUND;
    let k = shifted.to_bits().wrapping_sub(ROUND.to_bits()) as i32;
    let r = (y - kf * STEP_HI) - kf * STEP_LO;
    let j = (k & 31) as usize;
    // 2^m · TABLE_HI[j] by adding m to the exponent's bits (the result is a normal float).
    let scale = f32::from_bits(TABLE_HI[j].wrapping_add(((k >> 5) as u32) << 23));
    let em1 = (r + f32::from_bits(TABLE_REL[j])) + (r * r) * (0.5 + r * (1.0 / 6.0));
    // 1 + 2^m 2^(j/32) (1 + (e^r − 1)), the 1 added to the scale off the critical path.
    (1.0 + scale) + scale * em1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance from `got` to the exact value in units of the last place of the exact value
    /// rounded to f32.
    fn ulps(got: f32, exact: f64) -> f64 {
        let e = exact as f32;
        let ulp = f64::from(f32::from_bits(e.to_bits() + 1) - e);
        (f64::from(got) - exact).abs() / ulp
    }

    /// Every 1021st f32 in [−30, 30], both signs, and the ends.
    fn sample() -> impl Iterator<Item = f32> {
        let top = 30f32.to_bits();
        (0..=top).step_by(1021).chain([top]).flat_map(|b| [f32::from_bits(b), -f32::from_bits(b)])
    }

    #[test]
    fn one_plus_exp_and_the_sigmoid_are_within_their_ulp_bounds_of_the_f64_values() {
        let mut n = 0usize;
        for y in sample() {
            let got = one_plus_exp(y);
            let exact = 1.0 + f64::from(y).exp();
            let u = ulps(got, exact);
            assert!(u < 1.53, "1 + e^{y}: {got} vs {exact} ({u} ulp)");
            let (s, exact_s) = (1.0 / got, 1.0 / exact);
            let us = ulps(s, exact_s);
            assert!(us < 2.5, "sigmoid at {y}: {s} vs {exact_s} ({us} ulp)");
            n += 1;
        }
        assert!(n > 2_000_000, "{n} points");
    }

    #[test]
    fn the_table_is_two_to_the_j_over_32() {
        for j in 0..32 {
            let exact = (f64::from(j as u8) / 32.0).exp2();
            let (hi, rel) = (f32::from_bits(TABLE_HI[j]), f32::from_bits(TABLE_REL[j]));
            assert_eq!(hi, exact as f32, "hi {j}");
            let two = f64::from(hi) * (1.0 + f64::from(rel));
            assert!((two - exact).abs() < exact * 1e-14, "hi · (1 + rel) {j}: {two} vs {exact}");
        }
    }
}
