//! The 32 → 4 products in f32 with AVX2 intrinsics: `c = act(a·b + bias)` (a dense layer's
//! forward, the decoder's last layer and the encoder's at d = 4, bias and activation applied in
//! the store), `c = a·b` and `da += dc·bᵀ` (the backward of a 4 → 32 layer into its input), for
//! a (m × 32) and b (32 × 4).
//!
//! The blocked kernels of `kernels` hold one row's four sums in a 128-bit register, so a block
//! of four rows is four dependent chains of 32 additions. Here a block of eight rows is
//! transposed in registers, four inputs at a time, so a 256-bit register holds one output of
//! eight rows and each of b's values is broadcast to it, and two blocks run side by side:
//! eight chains in flight, no permute per product (a register of two rows' four sums, each
//! input permuted into its lanes, was 2.0–2.2× the blocked kernels on 256 rows; this is
//! 0.77–0.94× of that). Every sum is still the products in ascending input order
//! from zero, each multiply and add rounded on its own (no fused multiply-add), so the bits are
//! those of the plain kernels (tested); the bias and the activation are those of
//! `kernels::bias_act` on the stored sums (the sigmoid's exponential the same operations as
//! `exp_f32`, lane by lane), so the fused store gives its bits too.

#[cfg(target_arch = "x86_64")]
use core::arch::x86_64::{
    __m256, _mm_loadu_ps, _mm_storeu_ps, _mm256_add_ps, _mm256_castps_si256, _mm256_castps256_ps128,
    _mm256_castsi256_ps, _mm256_div_ps, _mm256_extractf128_ps, _mm256_max_ps, _mm256_min_ps, _mm256_mul_ps,
    _mm256_set_m128, _mm256_set1_epi32, _mm256_set1_ps, _mm256_setzero_ps, _mm256_shuffle_ps,
    _mm256_slli_epi32, _mm256_sub_epi32, _mm256_sub_ps, _mm256_unpackhi_ps, _mm256_unpacklo_ps,
    _mm256_xor_ps,
};

use crate::real::{EXP_LN2_HI, EXP_LN2_LO, EXP_ROUND};
use crate::tape::Act;

/// Inner dimension of the kernels.
pub(crate) const K: usize = 32;
/// Outputs per row.
pub(crate) const N: usize = 4;
/// Rows per block: four registers of two rows.
pub(crate) const ROWS: usize = 8;

/// What [`rows_avx2`] does with a row's four sums `s`.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Store<'a> {
    /// `c = s`.
    Set,
    /// `c += s`.
    Add,
    /// `c = act(s + bias)`, `bias` the four outputs' biases.
    BiasAct(&'a [f32], Act),
}

/// The sums `s[r][j] = Σ_l a[r][l] b[l][j]` (l ascending) of the first `m / ROWS * ROWS` rows,
/// written into `c` as `store` says; returns the number of rows done.
///
/// # Safety
/// The core must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn rows_avx2(a: &[f32], b: &[f32], c: &mut [f32], m: usize, store: Store<'_>) -> usize {
    let blocked = m / ROWS * ROWS;
    assert!(a.len() >= blocked * K && c.len() >= blocked * N && b.len() >= K * N, "operand lengths");
    let bias = match store {
        Store::BiasAct(bias, _) => {
            let bias = &bias[..N];
            // SAFETY: `bias` holds four f32, what a 128-bit unaligned load reads.
            let bias = unsafe { _mm_loadu_ps(bias.as_ptr()) };
            _mm256_set_m128(bias, bias)
        }
        Store::Set | Store::Add => _mm256_setzero_ps(),
    };
    let b: &[f32; K * N] = b[..K * N].try_into().expect("length checked above");
    let pairs = blocked / (2 * ROWS) * (2 * ROWS);
    let (a2, a1) = a[..blocked * K].split_at(pairs * K);
    let (c2, c1) = c[..blocked * N].split_at_mut(pairs * N);
    for (ablk, cblk) in a2.chunks_exact(2 * ROWS * K).zip(c2.chunks_exact_mut(2 * ROWS * N)) {
        t_blocks::<2>(ablk, b, cblk, store, bias);
    }
    for (ablk, cblk) in a1.chunks_exact(ROWS * K).zip(c1.chunks_exact_mut(ROWS * N)) {
        t_blocks::<1>(ablk, b, cblk, store, bias);
    }
    blocked
}

/// `G` blocks of eight rows of [`rows_avx2`] (`a` G·8 × 32, `c` G·8 × 4), one row per lane: a
/// block's rows transposed in registers four inputs at a time, so a register holds one input
/// of eight rows and each of b's values is broadcast (no permute per product); the sums go back
/// to rows in the store.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn t_blocks<const G: usize>(a: &[f32], b: &[f32; K * N], c: &mut [f32], store: Store<'_>, bias: __m256) {
    // acc[g][j]: output j of block g's rows, row r in lane r.
    let mut acc = [[_mm256_setzero_ps(); N]; G];
    for l in (0..K).step_by(4) {
        let cols: [[__m256; 4]; G] = core::array::from_fn(|g| {
            let blk = &a[g * ROWS * K..][..ROWS * K];
            // Register r: inputs l..l + 4 of row r (low half) and row r + 4 (high half).
            let rr: [__m256; 4] = core::array::from_fn(|r| {
                let (lo, hi) = (&blk[r * K + l..][..4], &blk[(r + 4) * K + l..][..4]);
                // SAFETY: both slices hold four f32, what a 128-bit unaligned load reads.
                unsafe { _mm256_set_m128(_mm_loadu_ps(hi.as_ptr()), _mm_loadu_ps(lo.as_ptr())) }
            });
            let (t0, t1) = (_mm256_unpacklo_ps(rr[0], rr[1]), _mm256_unpackhi_ps(rr[0], rr[1]));
            let (t2, t3) = (_mm256_unpacklo_ps(rr[2], rr[3]), _mm256_unpackhi_ps(rr[2], rr[3]));
            // Input l + i of rows 0..4 (low half) and 4..8 (high half), row order kept.
            [
                _mm256_shuffle_ps::<0x44>(t0, t2),
                _mm256_shuffle_ps::<0xEE>(t0, t2),
                _mm256_shuffle_ps::<0x44>(t1, t3),
                _mm256_shuffle_ps::<0xEE>(t1, t3),
            ]
        });
        for i in 0..4 {
            for j in 0..N {
                let w = _mm256_set1_ps(b[(l + i) * N + j]);
                for g in 0..G {
                    acc[g][j] = _mm256_add_ps(acc[g][j], _mm256_mul_ps(cols[g][i], w));
                }
            }
        }
    }
    for (acc, cblk) in acc.iter().zip(c.chunks_exact_mut(ROWS * N)) {
        // Back to rows: register v holds row v's four sums (low half) and row v + 4's (high).
        let (t0, t1) = (_mm256_unpacklo_ps(acc[0], acc[1]), _mm256_unpackhi_ps(acc[0], acc[1]));
        let (t2, t3) = (_mm256_unpacklo_ps(acc[2], acc[3]), _mm256_unpackhi_ps(acc[2], acc[3]));
        let rows = [
            _mm256_shuffle_ps::<0x44>(t0, t2),
            _mm256_shuffle_ps::<0xEE>(t0, t2),
            _mm256_shuffle_ps::<0x44>(t1, t3),
            _mm256_shuffle_ps::<0xEE>(t1, t3),
        ];
        let (top, bottom) = cblk.split_at_mut(4 * N);
        for ((sums, lo), hi) in rows.iter().zip(top.chunks_exact_mut(N)).zip(bottom.chunks_exact_mut(N)) {
            let out = match store {
                Store::Set => *sums,
                // SAFETY: `lo` and `hi` hold four f32 each, what a 128-bit unaligned load reads.
                Store::Add => _mm256_add_ps(
                    unsafe { _mm256_set_m128(_mm_loadu_ps(hi.as_ptr()), _mm_loadu_ps(lo.as_ptr())) },
                    *sums,
                ),
                Store::BiasAct(_, act) => {
                    let pre = _mm256_add_ps(*sums, bias);
                    match act {
                        Act::Identity => pre,
                        Act::Relu => _mm256_max_ps(pre, _mm256_setzero_ps()),
                        Act::Sigmoid => sigmoid(pre),
                    }
                }
            };
            // SAFETY: `lo` and `hi` hold four f32 each, what a 128-bit unaligned store writes.
            unsafe {
                _mm_storeu_ps(lo.as_mut_ptr(), _mm256_castps256_ps128(out));
                _mm_storeu_ps(hi.as_mut_ptr(), _mm256_extractf128_ps::<1>(out));
            }
        }
    }
}

/// The trainer's sigmoid `1 / (1 + exp_f32(−clamp(x, −30, 30)))` in eight lanes, each lane the
/// same operations in the same order as the scalar function, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn sigmoid(x: __m256) -> __m256 {
    let splat = _mm256_set1_ps;
    // clamp: 30 where x > 30, −30 where x < −30, else x (a NaN kept), as `f32::clamp`.
    let x = _mm256_max_ps(splat(-30.0), _mm256_min_ps(splat(30.0), x));
    let x = _mm256_xor_ps(x, splat(-0.0));
    // exp_f32, step by step, on its constants.
    let shifted = _mm256_add_ps(_mm256_mul_ps(x, splat(core::f32::consts::LOG2_E)), splat(EXP_ROUND));
    let k = _mm256_sub_ps(shifted, splat(EXP_ROUND));
    let r = _mm256_sub_ps(
        _mm256_sub_ps(x, _mm256_mul_ps(k, splat(EXP_LN2_HI))),
        _mm256_mul_ps(k, splat(EXP_LN2_LO)),
    );
    let mut p = splat(1.0 / 5040.0);
    for c in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = _mm256_add_ps(_mm256_mul_ps(p, r), splat(c));
    }
    let bits = _mm256_slli_epi32::<23>(_mm256_sub_epi32(
        _mm256_castps_si256(shifted),
        _mm256_set1_epi32(0x4B40_0000 - 127),
    ));
    let e = _mm256_mul_ps(p, _mm256_castsi256_ps(bits));
    _mm256_div_ps(splat(1.0), _mm256_add_ps(splat(1.0), e))
}

/// bᵀ of a 4 × 32 b, as the 32 × 4 operand of [`rows_avx2`].
pub(crate) fn transposed(b: &[f32]) -> [f32; K * N] {
    let mut bt = [0f32; K * N];
    for (j, brow) in b.chunks_exact(K).take(N).enumerate() {
        for (l, &v) in brow.iter().enumerate() {
            bt[l * N + j] = v;
        }
    }
    bt
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::Real;
    use crate::kernels::tests::data;
    use crate::kernels::{bias_act_body, mm_dyn, nt_dyn};
    use core::arch::x86_64::{_mm256_loadu_ps, _mm256_storeu_ps};

    /// Both kernels against the runtime-shape ones on the blocked rows, bit for bit, and the
    /// rows they leave for the caller.
    #[test]
    fn the_avx2_products_equal_the_plain_ones_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this core: the kernels are not used here");
            return;
        }
        for m in [0usize, 1, 7, 8, 9, 16, 23, 24, 40, 256] {
            let blocked = m / ROWS * ROWS;
            // Large and small magnitudes, so a changed summation order would show in the bits.
            let a: Vec<f32> =
                data(m * K, 1).iter().enumerate().map(|(i, v)| v * [1e3, 1.0, 1e-3][i % 3]).collect();
            // b one float into its buffer, so its rows are not 16-byte aligned (as on the tape).
            let b_buf = data(K * N + 1, 2);
            let b = &b_buf[1..];
            let (mut c1, mut c2) = (vec![7f32; m * N], vec![0f32; m * N]);
            // SAFETY: the core has AVX2 (checked above).
            assert_eq!(unsafe { rows_avx2(&a, b, &mut c1, m, Store::Set) }, blocked);
            mm_dyn(&a, b, &mut c2, m, K, N);
            assert_eq!(c1[..blocked * N], c2[..blocked * N], "c = a·b, m = {m}");
            assert!(c1[blocked * N..].iter().all(|&v| v == 7.0), "rows past the blocks untouched");
            let bn = data(N * K, 3);
            let (mut d1, mut d2) = (data(m * N, 4), data(m * N, 4));
            // SAFETY: as above.
            assert_eq!(unsafe { rows_avx2(&a, &transposed(&bn), &mut d1, m, Store::Add) }, blocked);
            nt_dyn(&a, &bn, &mut d2, m, K, N, true);
            assert_eq!(d1[..blocked * N], d2[..blocked * N], "da += dc·bᵀ, m = {m}");
            // The fused store against the product then the plain bias and activation pass; the
            // sums scaled up so the sigmoid meets its clamp, its flat ends and its middle.
            let bias_buf = data(N + 1, 5);
            let bias = &bias_buf[1..];
            let a: Vec<f32> = a.iter().map(|v| v * 1e-2).collect();
            for act in [Act::Identity, Act::Relu, Act::Sigmoid] {
                let (mut e1, mut e2) = (vec![7f32; m * N], vec![0f32; m * N]);
                // SAFETY: as above.
                assert_eq!(unsafe { rows_avx2(&a, b, &mut e1, m, Store::BiasAct(bias, act)) }, blocked);
                mm_dyn(&a, b, &mut e2, m, K, N);
                bias_act_body(&mut e2, bias, N, act);
                assert_eq!(e1[..blocked * N], e2[..blocked * N], "c = {act:?}(a·b + bias), m = {m}");
                assert!(e1[blocked * N..].iter().all(|&v| v == 7.0), "rows past the blocks untouched");
            }
        }
    }

    /// The eight-lane sigmoid against the scalar one, bit for bit, on a sweep through its whole
    /// range and past the clamp, and on the special values.
    #[test]
    fn the_eight_lane_sigmoid_equals_the_scalar_one_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this core: the kernel is not used here");
            return;
        }
        let mut xs: Vec<f32> = (-400_000..=400_000).map(|i| i as f32 * 1e-4).collect();
        xs.extend([0.0, -0.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MIN_POSITIVE, 1e-30, -1e-30]);
        xs.extend([17.0, 16.999_998, -87.5, 88.7, f32::MAX, f32::MIN]);
        while !xs.len().is_multiple_of(8) {
            xs.push(0.5);
        }
        for chunk in xs.chunks_exact(8) {
            let mut out = [0f32; 8];
            // SAFETY: the core has AVX2 (checked above); `chunk` and `out` hold eight f32.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sigmoid(_mm256_loadu_ps(chunk.as_ptr()))) };
            for (&x, &y) in chunk.iter().zip(&out) {
                let want = Real::sigmoid(x);
                assert!(y.to_bits() == want.to_bits() || (x.is_nan() && y.is_nan()), "sigmoid({x})");
            }
        }
    }
}
