//! The tape's dense kernels, row-major: `c = a·b`, `da += dc·bᵀ`, `db += aᵀ·dc`, and a dense
//! layer's bias and activation.
//!
//! One summation order for every path: each output element is the sum of its products in
//! ascending index order, starting from zero, and the accumulating kernels add that sum to the
//! destination once. The register-blocked kernels for the network's shapes (a width of 1, 2, 4
//! against 32) keep their accumulators in registers across the long dimension, and they give
//! the same bits as the plain runtime-shape kernels (tested), so a result never depends on
//! which path its shape took. On x86-64 each blocked kernel also has an AVX2 build, picked at
//! run time; it gives the same bits as the plain (SSE2) build (tested), only wider lanes.

use crate::Real;
#[cfg(target_arch = "x86_64")]
use crate::narrow;
use crate::tape::Act;

/// Whether this core has AVX2 (std caches the answer after the first question).
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// `f()`, its loops compiled for AVX2 where the core has it (f inlined into an AVX2 function),
/// plain elsewhere. For element-by-element loops and fixed-order sums: Rust never fuses a
/// multiply and an add, so the two builds give the same bits, only wider lanes.
#[inline(always)]
pub(crate) fn wide<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if avx2() {
        // SAFETY: the core has AVX2 (asked just above), the one requirement of the call.
        return unsafe { wide_avx2(f) };
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline(never)]
fn wide_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// For each blocked kernel (an `#[inline(always)]` body), a plain build and one compiled for
/// AVX2. Rust never fuses a multiply and an add on its own and the bodies fix every sum's
/// order, so the two give the same bits (tested); AVX2 only makes the lanes wider.
macro_rules! twins {
    ($($body:ident => $plain:ident, $wide:ident ($($arg:ident: $ty:ty),*);)*) => {$(
        #[inline(never)]
        fn $plain<T: Real, const N: usize, const K: usize>($($arg: $ty),*) {
            $body::<T, N, K>($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        #[inline(never)]
        fn $wide<T: Real, const N: usize, const K: usize>($($arg: $ty),*) {
            $body::<T, N, K>($($arg),*)
        }
    )*};
}

twins! {
    mm_rows4 => mm_rows4_plain, mm_rows4_avx2 (a: &[T], b: &[T], c: &mut [T], m: usize);
    mm_row => mm_row_plain, mm_row_avx2 (a: &[T], b: &[T], c: &mut [T], m: usize);
    mm_row_bias_relu => mm_row_bias_relu_plain, mm_row_bias_relu_avx2 (a: &[T], b: &[T], bias: &[T], c: &mut [T], m: usize);
    nt_row => nt_row_plain, nt_row_avx2 (dc: &[T], b: &[T], da: &mut [T], m: usize, add: bool);
    nt_rows8 => nt_rows8_plain, nt_rows8_avx2 (dc: &[T], b: &[T], da: &mut [T], m: usize, add: bool);
    nt_row_relu => nt_row_relu_plain, nt_row_relu_avx2 (dc: &[T], b: &[T], y: &[T], da: &mut [T], db: Option<&mut [T]>, m: usize);
    tn_whole => tn_whole_plain, tn_whole_avx2 (a: &[T], dc: &[T], db: &mut [T], m: usize);
    tn_lanes_k => tn_lanes_k_plain, tn_lanes_k_avx2 (a: &[T], dc: &[T], db: &mut [T], m: usize);
    tn_lanes_n => tn_lanes_n_plain, tn_lanes_n_avx2 (a: &[T], dc: &[T], db: &mut [T], m: usize);
    col_sums => col_sums_plain, col_sums_avx2 (dc: &[T], db: &mut [T], m: usize);
    relu_back_sums => relu_back_sums_plain, relu_back_sums_avx2 (g: &mut [T], y: &[T], db: &mut [T], m: usize);
}

/// Runs the blocked kernel listed for (n, k), its AVX2 build where the core has AVX2, and
/// `$fallback` for any other shape.
macro_rules! dispatch {
    ($n:expr, $k:expr, $fallback:expr, [$($plain:ident / $wide:ident [$(($N:literal, $K:literal)),*]),* $(,)?], $args:tt) => {
        match ($n, $k) {
            $($(($N, $K) => {
                #[cfg(target_arch = "x86_64")]
                if avx2() {
                    // SAFETY: the core has AVX2 (asked just above), the one requirement of
                    // calling a function compiled with `target_feature(enable = "avx2")`.
                    return unsafe { $wide::<T, $N, $K> $args };
                }
                $plain::<T, $N, $K> $args
            })*)*
            _ => $fallback,
        }
    };
}

/// c (m×n) = a (m×k) · b (k×n), c overwritten.
pub(crate) fn matmul<T: Real>(a: &[T], b: &[T], c: &mut [T], m: usize, k: usize, n: usize) {
    #[cfg(target_arch = "x86_64")]
    if (k, n) == (narrow::K, narrow::N)
        && avx2()
        && let (Some(a32), Some(b32), Some(c32)) = (T::as_f32(a), T::as_f32(b), T::as_f32_mut(c))
    {
        // SAFETY: the core has AVX2 (asked just above), the one requirement of both calls.
        unsafe {
            let done = narrow::rows_avx2(a32, b32, c32, m, narrow::Store::Set);
            return mm_rows4_avx2::<T, 4, 32>(&a[done * k..], b, &mut c[done * n..], m - done);
        }
    }
    dispatch!(n, k, mm_dyn(a, b, c, m, k, n), [
        mm_rows4_plain / mm_rows4_avx2 [
            (1, 1), (1, 2), (1, 4), (1, 32), (2, 1), (2, 2), (2, 4), (2, 32), (4, 1), (4, 2), (4, 4), (4, 32)
        ],
        mm_row_plain / mm_row_avx2 [(32, 1), (32, 2), (32, 4)],
    ], (a, b, c, m))
}

/// A dense layer's forward `c = act(a·b + bias)` (a m×k, b k×n, bias 1×n): the 32-wide ReLU
/// layers and (on AVX2) the 32 → 4 layers with the bias and activation in the product's store
/// (one pass over c instead of two), every other layer as [`matmul`] then [`bias_act`]. The same bits either way: each output is
/// its product sum, plus the bias, then the activation.
#[allow(clippy::too_many_arguments)] // a layer's operands and shape
pub(crate) fn dense_forward<T: Real>(
    a: &[T],
    b: &[T],
    bias: &[T],
    c: &mut [T],
    m: usize,
    k: usize,
    n: usize,
    act: Act,
) {
    if act == Act::Relu && n == 32 && matches!(k, 1 | 2 | 4) {
        return match k {
            1 => dense_relu32::<T, 1>(a, b, bias, c, m),
            2 => dense_relu32::<T, 2>(a, b, bias, c, m),
            _ => dense_relu32::<T, 4>(a, b, bias, c, m),
        };
    }
    #[cfg(target_arch = "x86_64")]
    if (k, n) == (narrow::K, narrow::N)
        && avx2()
        && let (Some(a32), Some(b32), Some(bias32), Some(c32)) =
            (T::as_f32(a), T::as_f32(b), T::as_f32(bias), T::as_f32_mut(c))
    {
        // SAFETY: the core has AVX2 (asked just above), the one requirement of the call.
        let done = unsafe { narrow::rows_avx2(a32, b32, c32, m, narrow::Store::BiasAct(bias32, act)) };
        let tail = &mut c[done * n..];
        matmul(&a[done * k..], b, tail, m - done, k, n);
        return bias_act(tail, bias, n, act);
    }
    matmul(a, b, c, m, k, n);
    bias_act(c, bias, n, act);
}

/// [`mm_row_bias_relu`] at (32, K), its AVX2 build where the core has AVX2.
fn dense_relu32<T: Real, const K: usize>(a: &[T], b: &[T], bias: &[T], c: &mut [T], m: usize) {
    #[cfg(target_arch = "x86_64")]
    if avx2() {
        // SAFETY: the core has AVX2 (asked just above), the one requirement of calling a
        // function compiled with `target_feature(enable = "avx2")`.
        return unsafe { mm_row_bias_relu_avx2::<T, 32, K>(a, b, bias, c, m) };
    }
    mm_row_bias_relu_plain::<T, 32, K>(a, b, bias, c, m)
}

/// da (m×k) += dc (m×n) · bᵀ, b (k×n); with `add = false`, da = dc · bᵀ (da's old values
/// unread: a gradient's first contribution, so its buffer needs no clearing). The same bits
/// either way but for the sign of a zero sum.
pub(crate) fn matmul_nt<T: Real>(dc: &[T], b: &[T], da: &mut [T], m: usize, n: usize, k: usize, add: bool) {
    #[cfg(target_arch = "x86_64")]
    if (n, k) == (narrow::K, narrow::N)
        && avx2()
        && let (Some(dc32), Some(b32), Some(da32)) = (T::as_f32(dc), T::as_f32(b), T::as_f32_mut(da))
    {
        let bt = narrow::transposed(b32);
        // SAFETY: the core has AVX2 (asked just above), the one requirement of these calls.
        unsafe {
            let done = if add {
                narrow::rows_avx2(dc32, &bt, da32, m, narrow::Store::Add)
            } else {
                narrow::rows_avx2(dc32, &bt, da32, m, narrow::Store::Set)
            };
            return nt_rows8_avx2::<T, 32, 4>(&dc[done * n..], b, &mut da[done * k..], m - done, add);
        }
    }
    dispatch!(n, k, nt_dyn(dc, b, da, m, n, k, add), [
        nt_row_plain / nt_row_avx2 [
            (1, 1), (1, 2), (1, 4), (1, 32), (2, 1), (2, 2), (2, 4), (2, 32), (4, 1), (4, 2), (4, 4), (4, 32)
        ],
        nt_rows8_plain / nt_rows8_avx2 [(32, 1), (32, 2), (32, 4)],
    ], (dc, b, da, m, add))
}

/// da (m×k) = dc (m×n) · bᵀ zeroed where `y` (m×k, a ReLU layer's output) is not positive, and
/// with `db` (1×k) db += its column sums: the gradient at that layer's pre-activation and its
/// bias's gradient when this product is its output's only contribution. One pass instead of
/// [`matmul_nt`] (`add = false`) then [`relu_back_col_sums`] (or [`relu_mask`]); the same bits.
#[allow(clippy::too_many_arguments)]
pub(crate) fn matmul_nt_relu<T: Real>(
    dc: &[T],
    b: &[T],
    y: &[T],
    da: &mut [T],
    db: Option<&mut [T]>,
    m: usize,
    n: usize,
    k: usize,
) {
    dispatch!(n, k, {
        matmul_nt(dc, b, da, m, n, k, false);
        match db {
            Some(db) => relu_back_col_sums(da, y, db, m, k),
            None => relu_mask(&mut da[..m * k], &y[..m * k]),
        }
    }, [
        nt_row_relu_plain / nt_row_relu_avx2 [(1, 32), (2, 32), (4, 32)],
    ], (dc, b, y, da, db, m))
}

/// db (k×n) += aᵀ · dc, a (m×k), dc (m×n); `scratch` holds the runtime-shape path's sums.
pub(crate) fn matmul_tn_acc<T: Real>(
    a: &[T],
    dc: &[T],
    db: &mut [T],
    m: usize,
    k: usize,
    n: usize,
    scratch: &mut Vec<T>,
) {
    dispatch!(n, k, tn_dyn(a, dc, db, m, k, n, scratch), [
        tn_whole_plain / tn_whole_avx2 [(1, 1), (1, 2), (1, 4), (2, 1), (2, 2), (2, 4), (4, 1), (4, 2), (4, 4)],
        tn_lanes_k_plain / tn_lanes_k_avx2 [(1, 32), (2, 32), (4, 32)],
        tn_lanes_n_plain / tn_lanes_n_avx2 [(32, 1), (32, 2), (32, 4)],
    ], (a, dc, db, m))
}

/// db (1×n) += the column sums of dc (m×n) (a bias's gradient).
pub(crate) fn column_sums_acc<T: Real>(dc: &[T], db: &mut [T], m: usize, n: usize) {
    dispatch!(n, 1, col_sums_dyn(dc, db, m, n), [
        col_sums_plain / col_sums_avx2 [(1, 1), (2, 1), (4, 1), (32, 1)],
    ], (dc, db, m))
}

/// A dense layer's bias and activation over its product `y` (m × n, row-major), in place:
/// `y = act(y + b)` element by element (the AVX2 build where the core has it, the same bits).
pub(crate) fn bias_act<T: Real>(y: &mut [T], bias: &[T], n: usize, act: Act) {
    #[cfg(target_arch = "x86_64")]
    if avx2() {
        // SAFETY: the core has AVX2 (asked just above), the one requirement of calling a
        // function compiled with `target_feature(enable = "avx2")`.
        return unsafe { bias_act_avx2(y, bias, n, act) };
    }
    bias_act_body(y, bias, n, act)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline(never)]
fn bias_act_avx2<T: Real>(y: &mut [T], bias: &[T], n: usize, act: Act) {
    bias_act_body(y, bias, n, act)
}

/// [`bias_act`]'s body: one loop per activation, so each vectorises.
#[inline(always)]
pub(crate) fn bias_act_body<T: Real>(y: &mut [T], bias: &[T], n: usize, act: Act) {
    let rows = y.chunks_exact_mut(n);
    match act {
        Act::Identity => rows.for_each(|row| row.iter_mut().zip(bias).for_each(|(v, &b)| *v += b)),
        Act::Relu => rows.for_each(|row| {
            row.iter_mut().zip(bias).for_each(|(v, &b)| {
                let pre = *v + b;
                *v = if pre > T::ZERO { pre } else { T::ZERO };
            })
        }),
        Act::Sigmoid => {
            // The bias row by row, then the sigmoid over the whole block (long loops vectorise).
            rows.for_each(|row| row.iter_mut().zip(bias).for_each(|(v, &b)| *v += b));
            y.iter_mut().for_each(|v| *v = v.sigmoid());
        }
    }
}

/// Lanes of the blocked kernels: two SSE or one AVX register of f32.
const LANES: usize = 8;

/// `b` (k×n) copied into a stack array.
#[inline(always)]
fn as_rows<T: Real, const N: usize, const K: usize>(b: &[T]) -> [[T; N]; K] {
    let mut out = [[T::ZERO; N]; K];
    for (dst, src) in out.iter_mut().zip(b.chunks_exact(N)) {
        dst.copy_from_slice(src);
    }
    out
}

/// `b` (k×n) transposed into a stack array (n×k), for the small operands that need it.
#[inline(always)]
fn transposed<T: Real, const N: usize, const K: usize>(b: &[T]) -> [[T; K]; N] {
    let mut bt = [[T::ZERO; K]; N];
    for (l, brow) in b.chunks_exact(N).take(K).enumerate() {
        for j in 0..N {
            bt[j][l] = brow[j];
        }
    }
    bt
}

/// `c = a·b` for a narrow output (N ≤ 4): four rows at a time, four independent chains.
#[inline(always)]
fn mm_rows4<T: Real, const N: usize, const K: usize>(a: &[T], b: &[T], c: &mut [T], m: usize) {
    let b = as_rows::<T, N, K>(b);
    let blocked = m / 4 * 4;
    for (cblk, ablk) in c[..blocked * N].chunks_exact_mut(4 * N).zip(a.chunks_exact(4 * K)) {
        let mut acc = [[T::ZERO; N]; 4];
        for l in 0..K {
            for j in 0..N {
                let w = b[l][j];
                for (r, acc) in acc.iter_mut().enumerate() {
                    acc[j] += ablk[r * K + l] * w;
                }
            }
        }
        for (dst, src) in cblk.chunks_exact_mut(N).zip(&acc) {
            dst.copy_from_slice(src);
        }
    }
    for (crow, arow) in
        c[blocked * N..].chunks_exact_mut(N).zip(a[blocked * K..].chunks_exact(K)).take(m - blocked)
    {
        row_times(arow, &b, crow);
    }
}

/// `c = a·b` one row at a time, the row's accumulators in registers.
#[inline(always)]
fn mm_row<T: Real, const N: usize, const K: usize>(a: &[T], b: &[T], c: &mut [T], m: usize) {
    let b = as_rows::<T, N, K>(b);
    for (crow, arow) in c.chunks_exact_mut(N).zip(a.chunks_exact(K)).take(m) {
        row_times(arow, &b, crow);
    }
}

/// `c = relu(a·b + bias)` one row at a time, the row's accumulators in registers: the product
/// sum, plus the bias, then the ReLU, as [`mm_row`] then [`bias_act`] give them.
#[inline(always)]
fn mm_row_bias_relu<T: Real, const N: usize, const K: usize>(
    a: &[T],
    b: &[T],
    bias: &[T],
    c: &mut [T],
    m: usize,
) {
    let b = as_rows::<T, N, K>(b);
    let bias: &[T; N] = bias[..N].try_into().expect("N biases");
    for (crow, arow) in c.chunks_exact_mut(N).zip(a.chunks_exact(K)).take(m) {
        let mut acc = [T::ZERO; N];
        for (&x, brow) in arow.iter().zip(&b) {
            for j in 0..N {
                acc[j] += x * brow[j];
            }
        }
        for ((dst, &s), &bj) in crow.iter_mut().zip(&acc).zip(bias) {
            let pre = s + bj;
            *dst = if pre > T::ZERO { pre } else { T::ZERO };
        }
    }
}

/// `crow = arow · b` with the row's N sums in registers.
#[inline(always)]
fn row_times<T: Real, const N: usize, const K: usize>(arow: &[T], b: &[[T; N]; K], crow: &mut [T]) {
    let mut acc = [T::ZERO; N];
    for (&x, brow) in arow.iter().zip(b) {
        for j in 0..N {
            acc[j] += x * brow[j];
        }
    }
    crow.copy_from_slice(&acc);
}

/// `c = a·b` for any shape.
pub(crate) fn mm_dyn<T: Real>(a: &[T], b: &[T], c: &mut [T], m: usize, k: usize, n: usize) {
    for (crow, arow) in c.chunks_exact_mut(n).zip(a.chunks_exact(k)).take(m) {
        crow.iter_mut().for_each(|x| *x = T::ZERO);
        for (&x, brow) in arow.iter().zip(b.chunks_exact(n)) {
            for (cj, &bj) in crow.iter_mut().zip(brow) {
                *cj += x * bj;
            }
        }
    }
}

/// `da += dc·bᵀ` one row at a time: the row's K sums in registers, bᵀ on the stack.
#[inline(always)]
fn nt_row<T: Real, const N: usize, const K: usize>(dc: &[T], b: &[T], da: &mut [T], m: usize, add: bool) {
    let bt = transposed::<T, N, K>(b);
    for (darow, drow) in da.chunks_exact_mut(K).zip(dc.chunks_exact(N)).take(m) {
        store(darow, &row_times_t(drow, &bt), add);
    }
}

/// One row of `dc·bᵀ`: its K sums, each from zero over the N products in order.
#[inline(always)]
fn row_times_t<T: Real, const N: usize, const K: usize>(drow: &[T], bt: &[[T; K]; N]) -> [T; K] {
    let mut acc = [T::ZERO; K];
    for (j, btj) in bt.iter().enumerate() {
        let d = drow[j];
        for l in 0..K {
            acc[l] += d * btj[l];
        }
    }
    acc
}

/// `da += dc·bᵀ` for a wide dc (N = 32) and a narrow da (K ≤ 4): eight rows at a time, so
/// eight independent chains run through the N products of each sum.
#[inline(always)]
fn nt_rows8<T: Real, const N: usize, const K: usize>(dc: &[T], b: &[T], da: &mut [T], m: usize, add: bool) {
    let bt = transposed::<T, N, K>(b);
    let blocked = m / 8 * 8;
    for (dablk, dcblk) in da[..blocked * K].chunks_exact_mut(8 * K).zip(dc.chunks_exact(8 * N)) {
        let mut acc = [[T::ZERO; K]; 8];
        for (j, btj) in bt.iter().enumerate() {
            for (r, acc) in acc.iter_mut().enumerate() {
                let d = dcblk[r * N + j];
                for l in 0..K {
                    acc[l] += d * btj[l];
                }
            }
        }
        for (dst, src) in dablk.chunks_exact_mut(K).zip(&acc) {
            store(dst, src, add);
        }
    }
    nt_row::<T, N, K>(&dc[blocked * N..], b, &mut da[blocked * K..], m - blocked, add);
}

/// [`nt_row`] storing each row's K sums masked where `y` is not positive, their column sums
/// added to `db` at the end (rows in order from zero, as [`relu_back_sums`] adds them).
#[inline(always)]
fn nt_row_relu<T: Real, const N: usize, const K: usize>(
    dc: &[T],
    b: &[T],
    y: &[T],
    da: &mut [T],
    db: Option<&mut [T]>,
    m: usize,
) {
    let bt = transposed::<T, N, K>(b);
    let mut col = [T::ZERO; K];
    for ((darow, drow), yrow) in da.chunks_exact_mut(K).zip(dc.chunks_exact(N)).zip(y.chunks_exact(K)).take(m)
    {
        let acc = row_times_t(drow, &bt);
        for l in 0..K {
            // A select, not a branch, so that it vectorises.
            let v = if yrow[l] > T::ZERO { acc[l] } else { T::ZERO };
            darow[l] = v;
            col[l] += v;
        }
    }
    if let Some(db) = db {
        for (g, s) in db.iter_mut().zip(col) {
            *g += s;
        }
    }
}

/// `dst += sums` (`add`) or `dst = sums`.
#[inline(always)]
fn store<T: Real>(dst: &mut [T], sums: &[T], add: bool) {
    if add {
        dst.iter_mut().zip(sums).for_each(|(g, &s)| *g += s);
    } else {
        dst.copy_from_slice(&sums[..dst.len()]);
    }
}

/// `da += dc·bᵀ` (or `da = dc·bᵀ`) for any shape.
pub(crate) fn nt_dyn<T: Real>(dc: &[T], b: &[T], da: &mut [T], m: usize, n: usize, k: usize, add: bool) {
    for (darow, drow) in da.chunks_exact_mut(k).zip(dc.chunks_exact(n)).take(m) {
        for (g, brow) in darow.iter_mut().zip(b.chunks_exact(n)) {
            let mut s = T::ZERO;
            for (&d, &w) in drow.iter().zip(brow) {
                s += d * w;
            }
            *g = if add { *g + s } else { s };
        }
    }
}

/// `db += aᵀ·dc` for small K × N: every sum in registers across all m rows.
#[inline(always)]
fn tn_whole<T: Real, const N: usize, const K: usize>(a: &[T], dc: &[T], db: &mut [T], m: usize) {
    let mut acc = [[T::ZERO; N]; K];
    for (arow, drow) in a.chunks_exact(K).zip(dc.chunks_exact(N)).take(m) {
        for l in 0..K {
            let x = arow[l];
            for j in 0..N {
                acc[l][j] += x * drow[j];
            }
        }
    }
    for (dst, src) in db.chunks_exact_mut(N).zip(&acc) {
        for (g, &s) in dst.iter_mut().zip(src) {
            *g += s;
        }
    }
}

/// `db += aᵀ·dc` for a wide a (K = 32) and a narrow dc (N ≤ 4): 2 · LANES rows of db at a
/// time, their N × 2 · LANES sums in registers across all m rows (twice the independent chains
/// of one LANES block: measured −9 % an epoch, the same bits).
#[inline(always)]
fn tn_lanes_k<T: Real, const N: usize, const K: usize>(a: &[T], dc: &[T], db: &mut [T], m: usize) {
    const W: usize = 2 * LANES;
    for lb in (0..K / W * W).step_by(W) {
        let mut acc = [[T::ZERO; W]; N];
        for (arow, drow) in a.chunks_exact(K).zip(dc.chunks_exact(N)).take(m) {
            let x: &[T; W] = arow[lb..lb + W].try_into().expect("W values");
            for (j, acc) in acc.iter_mut().enumerate() {
                let d = drow[j];
                for t in 0..W {
                    acc[t] += x[t] * d;
                }
            }
        }
        for t in 0..W {
            for (j, acc) in acc.iter().enumerate() {
                db[(lb + t) * N + j] += acc[t];
            }
        }
    }
    for l in K / W * W..K {
        let mut acc = [T::ZERO; N];
        for (arow, drow) in a.chunks_exact(K).zip(dc.chunks_exact(N)).take(m) {
            for j in 0..N {
                acc[j] += arow[l] * drow[j];
            }
        }
        for (g, s) in db[l * N..(l + 1) * N].iter_mut().zip(acc) {
            *g += s;
        }
    }
}

/// `db += aᵀ·dc` for a narrow a (K ≤ 4) and a wide dc (N = 32): 2 · LANES columns of db at a
/// time, their K × 2 · LANES sums in registers across all m rows.
#[inline(always)]
fn tn_lanes_n<T: Real, const N: usize, const K: usize>(a: &[T], dc: &[T], db: &mut [T], m: usize) {
    const W: usize = 2 * LANES;
    for jb in (0..N / W * W).step_by(W) {
        let mut acc = [[T::ZERO; W]; K];
        for (arow, drow) in a.chunks_exact(K).zip(dc.chunks_exact(N)).take(m) {
            let d: &[T; W] = drow[jb..jb + W].try_into().expect("W values");
            for (l, acc) in acc.iter_mut().enumerate() {
                let x = arow[l];
                for t in 0..W {
                    acc[t] += x * d[t];
                }
            }
        }
        for (l, acc) in acc.iter().enumerate() {
            for (g, &s) in db[l * N + jb..l * N + jb + W].iter_mut().zip(acc) {
                *g += s;
            }
        }
    }
    for j in N / W * W..N {
        let mut acc = [T::ZERO; K];
        for (arow, drow) in a.chunks_exact(K).zip(dc.chunks_exact(N)).take(m) {
            for l in 0..K {
                acc[l] += arow[l] * drow[j];
            }
        }
        for (l, s) in acc.into_iter().enumerate() {
            db[l * N + j] += s;
        }
    }
}

/// Column sums of dc (m × N) with the N sums in registers (K is unused: it is 1).
#[inline(always)]
fn col_sums<T: Real, const N: usize, const K: usize>(dc: &[T], db: &mut [T], m: usize) {
    let mut acc = [T::ZERO; N];
    for row in dc.chunks_exact(N).take(m) {
        for j in 0..N {
            acc[j] += row[j];
        }
    }
    for (g, s) in db.iter_mut().zip(acc) {
        *g += s;
    }
}

/// A ReLU layer's backward at its output: `g` (m×N, the output's gradient) becomes the
/// pre-activation's (zero where the output `y` is not positive), and its column sums are added
/// to `db` (the bias gradient), in one pass; the same bits as the mask then [`col_sums`].
#[inline(always)]
fn relu_back_sums<T: Real, const N: usize, const K: usize>(g: &mut [T], y: &[T], db: &mut [T], m: usize) {
    let mut acc = [T::ZERO; N];
    for (grow, yrow) in g.chunks_exact_mut(N).zip(y.chunks_exact(N)).take(m) {
        for j in 0..N {
            // A select, not a branch, so that it vectorises.
            let v = if yrow[j] > T::ZERO { grow[j] } else { T::ZERO };
            grow[j] = v;
            acc[j] += v;
        }
    }
    for (g, s) in db.iter_mut().zip(acc) {
        *g += s;
    }
}

/// [`relu_back_sums`] for any width: the ReLU mask on `g` (m×n, where `y` ≤ 0), then `db` += its
/// column sums.
pub(crate) fn relu_back_col_sums<T: Real>(g: &mut [T], y: &[T], db: &mut [T], m: usize, n: usize) {
    if n == 32 {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the core has AVX2 (asked just above), the one requirement of calling a
            // function compiled with `target_feature(enable = "avx2")`.
            return unsafe { relu_back_sums_avx2::<T, 32, 1>(g, y, db, m) };
        }
        return relu_back_sums_plain::<T, 32, 1>(g, y, db, m);
    }
    relu_mask(&mut g[..m * n], &y[..m * n]);
    col_sums_dyn(g, db, m, n);
}

/// `g` = 0 where `y` ≤ 0 (a ReLU's backward at its output).
pub(crate) fn relu_mask<T: Real>(g: &mut [T], y: &[T]) {
    // A select, not a branch, so that it vectorises.
    g.iter_mut().zip(y).for_each(|(g, &y)| *g = if y > T::ZERO { *g } else { T::ZERO });
}

/// Column sums of dc for any width.
pub(crate) fn col_sums_dyn<T: Real>(dc: &[T], db: &mut [T], m: usize, n: usize) {
    for j in 0..n {
        let mut s = T::ZERO;
        for row in dc.chunks_exact(n).take(m) {
            s += row[j];
        }
        db[j] += s;
    }
}

/// `db += aᵀ·dc` for any shape, the k × n sums gathered in `scratch`.
pub(crate) fn tn_dyn<T: Real>(
    a: &[T],
    dc: &[T],
    db: &mut [T],
    m: usize,
    k: usize,
    n: usize,
    scratch: &mut Vec<T>,
) {
    scratch.clear();
    scratch.resize(k * n, T::ZERO);
    for (arow, drow) in a.chunks_exact(k).zip(dc.chunks_exact(n)).take(m) {
        for (&x, srow) in arow.iter().zip(scratch.chunks_exact_mut(n)) {
            for (s, &d) in srow.iter_mut().zip(drow) {
                *s += x * d;
            }
        }
    }
    for (g, &s) in db.iter_mut().zip(scratch.iter()) {
        *g += s;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Deterministic values in [−1, 1] (xorshift), for the kernels' tests.
    pub(crate) fn data(len: usize, seed: u32) -> Vec<f32> {
        let mut x = seed.wrapping_mul(2_654_435_761) | 1;
        (0..len)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                (x as f32 / u32::MAX as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// Every (n, k) pair that has a blocked kernel, at batch sizes that leave every remainder.
    #[test]
    fn blocked_kernels_equal_the_runtime_shape_ones_bit_for_bit() {
        let widths = [1usize, 2, 4, 32, 3];
        let mut scratch = Vec::new();
        for m in [1usize, 7, 8, 9, 17, 256] {
            for n in widths {
                for k in widths {
                    let (a, b) = (data(m * k, 1), data(k * n, 2));
                    let (mut c1, mut c2) = (data(m * n, 9), data(m * n, 10));
                    matmul(&a, &b, &mut c1, m, k, n);
                    mm_dyn(&a, &b, &mut c2, m, k, n);
                    assert_eq!(c1, c2, "mm {m}×{k}·{k}×{n}");
                    let dc = data(m * n, 3);
                    let (d1, d2) = (data(m * k, 4), data(m * k, 4));
                    for add in [true, false] {
                        let (mut d1, mut d2) = (d1.clone(), d2.clone());
                        matmul_nt(&dc, &b, &mut d1, m, n, k, add);
                        nt_dyn(&dc, &b, &mut d2, m, n, k, add);
                        assert_eq!(d1, d2, "nt {m}×{n}·({k}×{n})ᵀ, add {add}");
                    }
                    let (mut g1, mut g2) = (data(k * n, 5), data(k * n, 5));
                    matmul_tn_acc(&a, &dc, &mut g1, m, k, n, &mut scratch);
                    tn_dyn(&a, &dc, &mut g2, m, k, n, &mut scratch);
                    assert_eq!(g1, g2, "tn ({m}×{k})ᵀ·{m}×{n}");
                    let (mut s1, mut s2) = (data(n, 6), data(n, 6));
                    column_sums_acc(&dc, &mut s1, m, n);
                    col_sums_dyn(&dc, &mut s2, m, n);
                    assert_eq!(s1, s2, "column sums {m}×{n}");
                }
            }
        }
    }

    /// The bias and activation pass's AVX2 build against its plain build, every activation.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn bias_act_avx2_equals_the_plain_build_bit_for_bit() {
        if !avx2() {
            return;
        }
        for n in [1usize, 2, 4, 32, 3] {
            let bias = data(n, 5);
            for act in [Act::Identity, Act::Relu, Act::Sigmoid] {
                let y: Vec<f32> = data(37 * n, 6).iter().map(|v| v * 40.0).collect();
                let (mut y1, mut y2) = (y.clone(), y);
                bias_act_body(&mut y1, &bias, n, act);
                // SAFETY: the core has AVX2 (checked above).
                unsafe { bias_act_avx2(&mut y2, &bias, n, act) };
                assert_eq!(y1, y2, "n = {n}, {act:?}");
            }
        }
    }

    /// The AVX2 build of every blocked kernel against its plain build, at every listed shape.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_builds_equal_the_plain_builds_bit_for_bit() {
        if !avx2() {
            eprintln!("no AVX2 on this core: only the plain builds run here");
            return;
        }
        macro_rules! same {
            ($plain:ident / $wide:ident, $out_len:expr, $($N:literal x $K:literal),*) => {
                $(same!(@one $plain / $wide, $out_len, $N x $K, []);)*
            };
            ($plain:ident / $wide:ident, $out_len:expr, $($N:literal x $K:literal),*; $add:ident) => {
                $(same!(@one $plain / $wide, $out_len, $N x $K, [, $add]);)*
            };
            (@one $plain:ident / $wide:ident, $out_len:expr, $N:literal x $K:literal, [$($extra:tt)*]) => {{
                let m = 37;
                let (x, w) = (data(m * 32, 1), data(32 * 32, 2));
                let (mut o1, mut o2) = (data($out_len(m, $N, $K), 3), data($out_len(m, $N, $K), 3));
                $plain::<f32, $N, $K>(&x, &w, &mut o1, m $($extra)*);
                // SAFETY: the core has AVX2 (checked at the top of the test).
                unsafe { $wide::<f32, $N, $K>(&x, &w, &mut o2, m $($extra)*) };
                assert_eq!(o1, o2, "{} N = {} K = {}", stringify!($plain), $N, $K);
            }};
        }
        let rows_n = |m: usize, n: usize, _k: usize| m * n;
        let rows_k = |m: usize, _n: usize, k: usize| m * k;
        let k_by_n = |_m: usize, n: usize, k: usize| k * n;
        same!(mm_rows4_plain / mm_rows4_avx2, rows_n, 1 x 1, 2 x 4, 4 x 32, 2 x 32);
        same!(mm_row_plain / mm_row_avx2, rows_n, 32 x 1, 32 x 2, 32 x 4);
        for add in [true, false] {
            same!(nt_row_plain / nt_row_avx2, rows_k, 1 x 1, 4 x 4, 2 x 32, 4 x 32; add);
            same!(nt_rows8_plain / nt_rows8_avx2, rows_k, 32 x 1, 32 x 2, 32 x 4; add);
        }
        same!(tn_whole_plain / tn_whole_avx2, k_by_n, 1 x 1, 2 x 4, 4 x 4);
        same!(tn_lanes_k_plain / tn_lanes_k_avx2, k_by_n, 1 x 32, 2 x 32, 4 x 32);
        same!(tn_lanes_n_plain / tn_lanes_n_avx2, k_by_n, 32 x 1, 32 x 2, 32 x 4);
        for n in [1usize, 2, 4, 32] {
            let m = 37;
            let dc = data(m * n, 7);
            let (mut s1, mut s2) = (data(n, 8), data(n, 8));
            match n {
                1 => col_sums_plain::<f32, 1, 1>(&dc, &mut s1, m),
                2 => col_sums_plain::<f32, 2, 1>(&dc, &mut s1, m),
                4 => col_sums_plain::<f32, 4, 1>(&dc, &mut s1, m),
                _ => col_sums_plain::<f32, 32, 1>(&dc, &mut s1, m),
            }
            // SAFETY: the core has AVX2 (checked at the top of the test).
            unsafe {
                match n {
                    1 => col_sums_avx2::<f32, 1, 1>(&dc, &mut s2, m),
                    2 => col_sums_avx2::<f32, 2, 1>(&dc, &mut s2, m),
                    4 => col_sums_avx2::<f32, 4, 1>(&dc, &mut s2, m),
                    _ => col_sums_avx2::<f32, 32, 1>(&dc, &mut s2, m),
                }
            }
            assert_eq!(s1, s2, "column sums of width {n}");
        }
    }

    /// The fused layer forward against the product then the bias-and-activation pass, both
    /// builds of the fused kernel, every activation and width, bit for bit.
    #[test]
    fn the_fused_layer_forward_equals_the_product_then_the_bias_and_activation() {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for m in [1usize, 7, 9, 256] {
            for n in [1usize, 2, 4, 32, 3] {
                for k in [1usize, 2, 4, 32, 3] {
                    let (a, b, bias) = (data(m * k, 1), data(k * n, 2), data(n, 3));
                    // Zeros of both signs in the inputs and biases too, so a sum that is a zero
                    // of the other sign would show.
                    let zeros = |v: &[f32]| -> Vec<f32> {
                        v.iter().enumerate().map(|(i, &x)| [x, 0.0, -0.0, x][i % 4]).collect()
                    };
                    for (a, b, bias) in
                        [(a.clone(), b.clone(), bias.clone()), (zeros(&a), zeros(&b), zeros(&bias))]
                    {
                        for act in [Act::Identity, Act::Relu, Act::Sigmoid] {
                            let (mut c1, mut c2) = (data(m * n, 4), data(m * n, 5));
                            dense_forward(&a, &b, &bias, &mut c1, m, k, n, act);
                            mm_dyn(&a, &b, &mut c2, m, k, n);
                            bias_act_body(&mut c2, &bias, n, act);
                            assert_eq!(bits(&c1), bits(&c2), "{m}×{k}·{k}×{n}, {act:?}");
                            if n == 32 && act == Act::Relu && k <= 4 {
                                let mut c3 = data(m * n, 6);
                                match k {
                                    1 => mm_row_bias_relu_plain::<f32, 32, 1>(&a, &b, &bias, &mut c3, m),
                                    2 => mm_row_bias_relu_plain::<f32, 32, 2>(&a, &b, &bias, &mut c3, m),
                                    4 => mm_row_bias_relu_plain::<f32, 32, 4>(&a, &b, &bias, &mut c3, m),
                                    _ => c3.clone_from(&c2),
                                }
                                assert_eq!(bits(&c3), bits(&c2), "plain build, {m}×{k}·{k}×32");
                            }
                        }
                    }
                }
            }
        }
    }

    /// The ReLU backward with the bias gradient in one pass against the mask then the column
    /// sums, both builds, bit for bit.
    #[test]
    fn the_fused_relu_backward_equals_the_mask_then_the_column_sums() {
        for m in [1usize, 7, 9, 256] {
            for n in [1usize, 2, 4, 32, 3] {
                let (g, y) = (data(m * n, 1), data(m * n, 2));
                let (mut g1, mut db1) = (g.clone(), data(n, 3));
                relu_back_col_sums(&mut g1, &y, &mut db1, m, n);
                let (mut g2, mut db2) = (g.clone(), data(n, 3));
                g2.iter_mut().zip(&y).for_each(|(g, &y)| *g = if y > 0.0 { *g } else { 0.0 });
                col_sums_dyn(&g2, &mut db2, m, n);
                assert_eq!((&g1, &db1), (&g2, &db2), "{m}×{n}");
                if n == 32 {
                    let (mut g3, mut db3) = (g.clone(), data(n, 3));
                    relu_back_sums_plain::<f32, 32, 1>(&mut g3, &y, &mut db3, m);
                    assert_eq!((&g3, &db3), (&g2, &db2), "plain build, {m}×32");
                }
            }
        }
    }

    /// The product into a ReLU layer's gradient with its mask and bias sums in the store
    /// against the product, then the mask and the column sums: every width (the blocked ones
    /// and the runtime-shape path), with and without the bias, both builds, bit for bit.
    #[test]
    fn the_product_with_the_relu_backward_in_its_store_equals_the_two_passes() {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for m in [1usize, 7, 9, 256] {
            for n in [1usize, 2, 4, 32, 3] {
                for k in [32usize, 4, 3] {
                    let (dc, b, y) = (data(m * n, 1), data(k * n, 2), data(m * k, 3));
                    let (mut da2, mut db2) = (data(m * k, 4), data(k, 5));
                    matmul_nt(&dc, &b, &mut da2, m, n, k, false);
                    let mut da_mask = da2.clone();
                    relu_back_col_sums(&mut da2, &y, &mut db2, m, k);
                    relu_mask(&mut da_mask, &y);
                    let (mut da1, mut db1) = (data(m * k, 6), data(k, 5));
                    matmul_nt_relu(&dc, &b, &y, &mut da1, Some(&mut db1), m, n, k);
                    assert_eq!((bits(&da1), bits(&db1)), (bits(&da2), bits(&db2)), "{m}×{n}·({k}×{n})ᵀ");
                    let mut da3 = data(m * k, 7);
                    matmul_nt_relu(&dc, &b, &y, &mut da3, None, m, n, k);
                    assert_eq!(bits(&da3), bits(&da_mask), "{m}×{n}·({k}×{n})ᵀ, no bias");
                    if k == 32 && n <= 4 && n != 3 {
                        let (mut da4, mut db4) = (data(m * k, 8), data(k, 5));
                        match n {
                            1 => nt_row_relu_plain::<f32, 1, 32>(&dc, &b, &y, &mut da4, Some(&mut db4), m),
                            2 => nt_row_relu_plain::<f32, 2, 32>(&dc, &b, &y, &mut da4, Some(&mut db4), m),
                            _ => nt_row_relu_plain::<f32, 4, 32>(&dc, &b, &y, &mut da4, Some(&mut db4), m),
                        }
                        assert_eq!(
                            (bits(&da4), bits(&db4)),
                            (bits(&da2), bits(&db2)),
                            "plain build, {m}×{n}"
                        );
                    }
                }
            }
        }
    }

    /// The kernels against a plain f64 triple loop (values, not only agreement).
    #[test]
    fn kernels_compute_the_products() {
        let (m, k, n) = (9, 32, 4);
        let (a, b, dc) = (data(m * k, 1), data(k * n, 2), data(m * n, 3));
        let at = |i: usize, l: usize| f64::from(a[i * k + l]);
        let mut c = vec![0f32; m * n];
        matmul(&a, &b, &mut c, m, k, n);
        let mut da = vec![0f32; m * k];
        matmul_nt(&dc, &b, &mut da, m, n, k, true);
        let mut db = vec![1f32; k * n];
        matmul_tn_acc(&a, &dc, &mut db, m, k, n, &mut Vec::new());
        for i in 0..m {
            for j in 0..n {
                let want: f64 = (0..k).map(|l| at(i, l) * f64::from(b[l * n + j])).sum();
                assert!((f64::from(c[i * n + j]) - want).abs() < 1e-5);
            }
            for l in 0..k {
                let want: f64 = (0..n).map(|j| f64::from(dc[i * n + j]) * f64::from(b[l * n + j])).sum();
                assert!((f64::from(da[i * k + l]) - want).abs() < 1e-5);
            }
        }
        for l in 0..k {
            for j in 0..n {
                let want: f64 = 1.0 + (0..m).map(|i| at(i, l) * f64::from(dc[i * n + j])).sum::<f64>();
                assert!((f64::from(db[l * n + j]) - want).abs() < 1e-5);
            }
        }
    }
}
