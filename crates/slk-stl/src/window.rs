//! O(1)-amortised sliding windows: a monotonic deque for min/max (Lemire), and a two-stack
//! queue over the bounded-until aggregate. Both work forward in time, so the offline
//! evaluator and the online monitor share them.

/// A sliding-window min (or max) over (index, value) pairs pushed in index order: a
/// monotonic deque in a ring buffer that grows only when the window holds more samples.
#[derive(Debug, Clone)]
pub(crate) struct MonoDeque {
    idx: Vec<usize>,
    val: Vec<f64>,
    head: usize,
    len: usize,
    mask: usize,
    is_min: bool,
}

impl MonoDeque {
    pub fn new(is_min: bool) -> Self {
        Self::with_capacity(is_min, 16)
    }

    pub fn with_capacity(is_min: bool, cap: usize) -> Self {
        let cap = cap.max(2).next_power_of_two();
        MonoDeque { idx: vec![0; cap], val: vec![0.0; cap], head: 0, len: 0, mask: cap - 1, is_min }
    }

    fn grow(&mut self) {
        let cap = self.idx.len();
        let (mut idx, mut val) = (vec![0; 2 * cap], vec![0.0; 2 * cap]);
        for i in 0..self.len {
            idx[i] = self.idx[(self.head + i) & self.mask];
            val[i] = self.val[(self.head + i) & self.mask];
        }
        (self.idx, self.val, self.head, self.mask) = (idx, val, 0, 2 * cap - 1);
    }

    /// Adds sample `j` with value `v`; samples it dominates leave.
    #[inline]
    pub fn push(&mut self, j: usize, v: f64) {
        while self.len > 0 {
            let last = self.val[(self.head + self.len - 1) & self.mask];
            let dominated = if self.is_min { last >= v } else { last <= v };
            if !dominated {
                break;
            }
            self.len -= 1;
        }
        if self.len == self.idx.len() {
            self.grow();
        }
        let at = (self.head + self.len) & self.mask;
        self.idx[at] = j;
        self.val[at] = v;
        self.len += 1;
    }

    /// Drops samples with index below `lo`.
    #[inline]
    pub fn expire(&mut self, lo: usize) {
        while self.len > 0 && self.idx[self.head] < lo {
            self.head = (self.head + 1) & self.mask;
            self.len -= 1;
        }
    }

    /// The window's min (max), or +∞ (−∞) when empty.
    #[inline]
    pub fn get(&self) -> f64 {
        if self.len > 0 {
            self.val[self.head]
        } else if self.is_min {
            f64::INFINITY
        } else {
            f64::NEG_INFINITY
        }
    }
}

/// `out[k] = min (max) of x over k+a..=k+b`, the window cut at the end of x; empty → ±∞.
#[cfg(test)]
pub(crate) fn sliding(x: &[f64], a: usize, b: usize, is_min: bool) -> Vec<f64> {
    let mut v = x.to_vec();
    sliding_in_place(&mut v, a, b, is_min);
    v
}

/// [`sliding`] overwriting its input, by the van Herk / Gil–Werman block scheme: with blocks
/// of the window's length L, a window meets at most two blocks, so its extreme is that of a
/// block suffix and a block prefix. Three branch-free passes, whatever L; min and max are
/// exact, so the result equals the deque's (and the naive scan's). `scratch` is reused.
pub(crate) fn sliding_blocks(x: &mut [f64], a: usize, b: usize, is_min: bool, scratch: &mut Vec<f64>) {
    if is_min { blocks::<true>(x, a, b, scratch) } else { blocks::<false>(x, a, b, scratch) }
}

/// The extreme of all of `x` (not empty) as [`sliding_blocks`] gives it to a window that
/// covers `x`: its comparisons, in its order (from the last sample back).
pub(crate) fn block_extreme(x: &[f64], is_min: bool) -> f64 {
    let last = x[x.len() - 1];
    if is_min {
        x.iter().rev().fold(last, |p, &q| if q < p { q } else { p })
    } else {
        x.iter().rev().fold(last, |p, &q| if q > p { q } else { p })
    }
}

fn blocks<const MIN: bool>(x: &mut [f64], a: usize, b: usize, scratch: &mut Vec<f64>) {
    let n = x.len();
    if n == 0 {
        return;
    }
    // A plain comparison (one instruction); the signals hold no NaN.
    let pick = |p: f64, q: f64| {
        if MIN {
            if q < p { q } else { p }
        } else if q > p {
            q
        } else {
            p
        }
    };
    let empty = if MIN { f64::INFINITY } else { f64::NEG_INFINITY };
    let len = b.saturating_sub(a).saturating_add(1).min(n);
    if scratch.len() < 2 * n {
        scratch.resize(2 * n, 0.0);
    }
    let (g, h) = scratch[..2 * n].split_at_mut(n);
    // g: running extreme from each block's start; h: from each block's end (cut at n).
    for (gb, xb) in g.chunks_mut(len).zip(x.chunks(len)) {
        let mut acc = xb[0];
        for (gi, &xi) in gb.iter_mut().zip(xb) {
            acc = pick(acc, xi);
            *gi = acc;
        }
    }
    for (hb, xb) in h.chunks_mut(len).zip(x.chunks(len)) {
        let mut acc = xb[xb.len() - 1];
        for (hi, &xi) in hb.iter_mut().zip(xb).rev() {
            acc = pick(acc, xi);
            *hi = acc;
        }
    }
    // Window k is s..=e with s = k + a. It lies in one block when s starts a block (full
    // window) or when s is in the last block (window cut at n); then h[s] alone covers it.
    let last_start = (n - 1) / len * len;
    let mut r = a % len; // s mod len, kept without dividing
    for k in 0..n {
        let s = k.saturating_add(a);
        if s >= n {
            x[k..].fill(empty);
            break;
        }
        let one_block = r == 0 || s >= last_start;
        x[k] = if one_block { h[s] } else { pick(h[s], g[(s + len - 1).min(n - 1)]) };
        r += 1;
        if r == len {
            r = 0;
        }
    }
}

/// [`sliding`] overwriting its input with the monotonic deque: `x[k]` is replaced once every
/// sample up to k+b has entered the deque, and x[k] itself entered before that.
pub(crate) fn sliding_in_place(x: &mut [f64], a: usize, b: usize, is_min: bool) {
    let n = x.len();
    let mut dq = MonoDeque::with_capacity(is_min, b.saturating_sub(a).saturating_add(2).min(n + 1));
    let mut next = 0usize;
    for k in 0..n {
        let hi = k.saturating_add(b).min(n - 1);
        while next <= hi {
            dq.push(next, x[next]);
            next += 1;
        }
        dq.expire(k.saturating_add(a));
        x[k] = dq.get();
    }
}

/// Aggregate of a stretch j = s..=e for bounded until: `f = max_j min(ψ_j, min_{s≤i<j} φ_i)`,
/// `m = min φ` over the stretch. Combining in time order is associative (min/max lattice).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct UntilAgg {
    pub f: f64,
    pub m: f64,
}

impl UntilAgg {
    pub const EMPTY: UntilAgg = UntilAgg { f: f64::NEG_INFINITY, m: f64::INFINITY };

    #[inline]
    pub fn leaf(psi: f64, phi: f64) -> Self {
        UntilAgg { f: psi, m: phi }
    }

    /// `self` followed by `later`.
    #[inline]
    pub fn then(self, later: UntilAgg) -> UntilAgg {
        UntilAgg { f: self.f.max(self.m.min(later.f)), m: self.m.min(later.m) }
    }
}

/// A FIFO window over until leaves with O(1)-amortised push, pop and query (two stacks).
#[derive(Debug, Clone, Default)]
pub(crate) struct UntilQueue {
    /// Front stack: `front[i]` aggregates itself and everything nearer the back of the front.
    front: Vec<UntilAgg>,
    back: Vec<UntilAgg>,
    back_agg: Option<UntilAgg>,
}

impl UntilQueue {
    #[inline]
    pub fn push(&mut self, leaf: UntilAgg) {
        self.back_agg = Some(match self.back_agg {
            None => leaf,
            Some(a) => a.then(leaf),
        });
        self.back.push(leaf);
    }

    /// Removes the oldest leaf (no-op when empty).
    #[inline]
    pub fn pop(&mut self) {
        if self.front.is_empty() {
            let mut agg: Option<UntilAgg> = None;
            while let Some(leaf) = self.back.pop() {
                let a = match agg {
                    None => leaf,
                    Some(later) => leaf.then(later),
                };
                self.front.push(a);
                agg = Some(a);
            }
            self.back_agg = None;
        }
        self.front.pop();
    }

    /// Aggregate of the whole window, oldest first.
    #[inline]
    pub fn get(&self) -> UntilAgg {
        let front = self.front.last().copied().unwrap_or(UntilAgg::EMPTY);
        match self.back_agg {
            None => front,
            Some(b) => front.then(b),
        }
    }
}

/// `out[k] = max_{j=k+a..=k+b} min(ψ_j, min_{k≤i<j} φ_i)`, windows cut at the end; empty → −∞.
///
/// Uses `ρ(k) = min(min φ over k..k+a−1, U(k+a))` with U the until of window b − a starting at
/// its own first sample, computed by [`UntilQueue`] in one forward pass.
pub(crate) fn until(phi: &[f64], psi: &[f64], a: usize, b: usize) -> Vec<f64> {
    let n = phi.len();
    let w = b - a;
    // U(m) for every m.
    let mut u = Vec::with_capacity(n);
    let mut q = UntilQueue::default();
    let mut next = 0usize;
    for m in 0..n {
        let hi = m.saturating_add(w).min(n - 1);
        while next <= hi {
            q.push(UntilAgg::leaf(psi[next], phi[next]));
            next += 1;
        }
        if m > 0 {
            q.pop();
        }
        u.push(q.get().f);
    }
    let prefix = if a > 0 {
        let mut p = phi.to_vec();
        sliding_in_place(&mut p, 0, a - 1, true);
        Some(p)
    } else {
        None
    };
    (0..n)
        .map(|k| match k.checked_add(a).filter(|&m| m < n) {
            None => f64::NEG_INFINITY,
            Some(m) => match &prefix {
                Some(p) => p[k].min(u[m]),
                None => u[m],
            },
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[f64], a: usize, b: usize, is_min: bool) -> Vec<f64> {
        (0..x.len())
            .map(|k| {
                let w = x.iter().skip(k + a).take(b - a + 1);
                if is_min {
                    w.fold(f64::INFINITY, |m, &v| m.min(v))
                } else {
                    w.fold(f64::NEG_INFINITY, |m, &v| m.max(v))
                }
            })
            .collect()
    }

    #[test]
    fn sliding_matches_naive_and_handles_ends() {
        let x: Vec<f64> = (0..57).map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.5).collect();
        for (a, b) in [(0, 0), (0, 3), (2, 9), (10, 10), (50, 70), (0, 100)] {
            assert_eq!(sliding(&x, a, b, true), naive(&x, a, b, true), "min [{a},{b}]");
            assert_eq!(sliding(&x, a, b, false), naive(&x, a, b, false), "max [{a},{b}]");
        }
        assert_eq!(sliding(&[1.0, 2.0], 5, 6, true), vec![f64::INFINITY; 2]);
        assert!(sliding(&[], 0, 3, true).is_empty());
    }

    #[test]
    fn block_scheme_equals_the_deque() {
        let x: Vec<f64> = (0..203).map(|i| ((i * 7919 % 101) as f64).sin()).collect();
        let mut scratch = Vec::new();
        for (a, b) in [(0, 0), (0, 1), (0, 7), (3, 10), (0, 202), (5, 500), (250, 300), (0, usize::MAX)] {
            for is_min in [true, false] {
                let mut v = x.clone();
                sliding_blocks(&mut v, a, b, is_min, &mut scratch);
                assert_eq!(v, naive(&x, a, b.min(1000), is_min), "[{a},{b}] min={is_min}");
                assert_eq!(v, sliding(&x, a, b, is_min));
            }
        }
    }

    #[test]
    fn until_matches_its_definition() {
        let phi: Vec<f64> = (0..40).map(|i| ((i * 13 % 7) as f64) - 3.0).collect();
        let psi: Vec<f64> = (0..40).map(|i| ((i * 5 % 9) as f64) - 4.0).collect();
        for (a, b) in [(0, 0), (0, 4), (1, 1), (2, 7), (30, 45)] {
            let want: Vec<f64> = (0..40)
                .map(|k| {
                    (k + a..=(k + b).min(39))
                        .map(|j| (k..j).map(|i| phi[i]).fold(psi[j], f64::min))
                        .fold(f64::NEG_INFINITY, f64::max)
                })
                .collect();
            assert_eq!(until(&phi, &psi, a, b), want, "[{a},{b}]");
        }
    }
}
