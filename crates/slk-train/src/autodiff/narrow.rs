//! The 32 → 4 products in f32 with AVX2 intrinsics: `c = a·b` (a dense layer's forward, the
//! decoder's last layer and the encoder's at d = 4) and `da += dc·bᵀ` (the backward of a 4 → 32
//! layer into its input), for a (m × 32) and b (32 × 4).
//!
//! The blocked kernels of `kernels` hold one row's four sums in a 128-bit register, so a block
//! of four rows is four dependent chains of 32 additions; here a 256-bit register holds two
//! rows' sums and a block of eight rows four such registers: twice the lanes per instruction
//! (measured 2.0–2.2× on 256 rows). Every sum is still the products in ascending input order
//! from zero, each multiply and add rounded on its own (no fused multiply-add), so the bits are
//! those of the plain kernels (tested).

#[cfg(target_arch = "x86_64")]
use core::arch::x86_64::{
    __m256, _mm_loadu_ps, _mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_permute_ps, _mm256_set_m128,
    _mm256_setzero_ps, _mm256_storeu_ps,
};

/// Inner dimension of the kernels.
pub(crate) const K: usize = 32;
/// Outputs per row.
pub(crate) const N: usize = 4;
/// Rows per block: four registers of two rows.
pub(crate) const ROWS: usize = 8;

/// The sums `s[r][j] = Σ_l a[r][l] b[l][j]` (l ascending) of the first `m / ROWS * ROWS` rows,
/// stored into `c` (`ADD = false`) or added to it (`ADD = true`); returns the number of rows done.
///
/// # Safety
/// The core must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn rows_avx2<const ADD: bool>(a: &[f32], b: &[f32], c: &mut [f32], m: usize) -> usize {
    let blocked = m / ROWS * ROWS;
    assert!(a.len() >= blocked * K && c.len() >= blocked * N && b.len() >= K * N, "operand lengths");
    for (ablk, cblk) in
        a[..blocked * K].chunks_exact(ROWS * K).zip(c[..blocked * N].chunks_exact_mut(ROWS * N))
    {
        let mut acc = [_mm256_setzero_ps(); ROWS / 2];
        for l in (0..K).step_by(4) {
            // Register v: inputs l..l + 4 of rows 2v (low half) and 2v + 1 (high half).
            let av: [__m256; ROWS / 2] = core::array::from_fn(|v| {
                let (lo, hi) = (&ablk[2 * v * K + l..][..4], &ablk[(2 * v + 1) * K + l..][..4]);
                // SAFETY: both slices hold four f32 (bounds-checked above), what a 128-bit
                // unaligned load reads.
                unsafe { _mm256_set_m128(_mm_loadu_ps(hi.as_ptr()), _mm_loadu_ps(lo.as_ptr())) }
            });
            macro_rules! input {
                ($i:literal) => {{
                    let w = &b[(l + $i) * N..][..N];
                    // SAFETY: `w` holds the four f32 of b's row l + i, what a 128-bit
                    // unaligned load reads.
                    let w = unsafe { _mm_loadu_ps(w.as_ptr()) };
                    let w = _mm256_set_m128(w, w);
                    for (acc, &x) in acc.iter_mut().zip(&av) {
                        // Input l + i of both rows, in every lane of its half.
                        let x = _mm256_permute_ps::<{ $i * 0x55 }>(x);
                        *acc = _mm256_add_ps(*acc, _mm256_mul_ps(x, w));
                    }
                }};
            }
            input!(0);
            input!(1);
            input!(2);
            input!(3);
        }
        for (acc, dst) in acc.iter().zip(cblk.chunks_exact_mut(2 * N)) {
            let out = if ADD {
                // SAFETY: `dst` holds eight f32, what a 256-bit unaligned load reads.
                _mm256_add_ps(unsafe { _mm256_loadu_ps(dst.as_ptr()) }, *acc)
            } else {
                *acc
            };
            // SAFETY: `dst` holds eight f32, what a 256-bit unaligned store writes.
            unsafe { _mm256_storeu_ps(dst.as_mut_ptr(), out) };
        }
    }
    blocked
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
    use crate::autodiff::kernels::tests::data;
    use crate::autodiff::kernels::{mm_dyn, nt_dyn};

    /// Both kernels against the runtime-shape ones on the blocked rows, bit for bit, and the
    /// rows they leave for the caller.
    #[test]
    fn the_avx2_products_equal_the_plain_ones_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this core: the kernels are not used here");
            return;
        }
        for m in [0usize, 1, 7, 8, 9, 16, 23, 256] {
            let blocked = m / ROWS * ROWS;
            // Large and small magnitudes, so a changed summation order would show in the bits.
            let a: Vec<f32> =
                data(m * K, 1).iter().enumerate().map(|(i, v)| v * [1e3, 1.0, 1e-3][i % 3]).collect();
            // b one float into its buffer, so its rows are not 16-byte aligned (as on the tape).
            let b_buf = data(K * N + 1, 2);
            let b = &b_buf[1..];
            let (mut c1, mut c2) = (vec![7f32; m * N], vec![0f32; m * N]);
            // SAFETY: the core has AVX2 (checked above).
            assert_eq!(unsafe { rows_avx2::<false>(&a, b, &mut c1, m) }, blocked);
            mm_dyn(&a, b, &mut c2, m, K, N);
            assert_eq!(c1[..blocked * N], c2[..blocked * N], "c = a·b, m = {m}");
            assert!(c1[blocked * N..].iter().all(|&v| v == 7.0), "rows past the blocks untouched");
            let bn = data(N * K, 3);
            let (mut d1, mut d2) = (data(m * N, 4), data(m * N, 4));
            // SAFETY: as above.
            assert_eq!(unsafe { rows_avx2::<true>(&a, &transposed(&bn), &mut d1, m) }, blocked);
            nt_dyn(&a, &bn, &mut d2, m, K, N, true);
            assert_eq!(d1[..blocked * N], d2[..blocked * N], "da += dc·bᵀ, m = {m}");
        }
    }
}
