//! O(1)-amortised sliding windows: a monotonic deque for min/max (Lemire), and a two-stack
//! queue over the bounded-until aggregate. Both work forward in time, so the offline
//! evaluator and the online monitor share them.

/// A sliding-window min (or max) over (index, value) pairs pushed in index order.
#[derive(Debug, Clone)]
pub(crate) struct MonoDeque {
    idx: Vec<usize>,
    val: Vec<f64>,
    head: usize,
    is_min: bool,
}

impl MonoDeque {
    pub fn new(is_min: bool) -> Self {
        MonoDeque { idx: Vec::new(), val: Vec::new(), head: 0, is_min }
    }

    /// Adds sample `j` with value `v`; samples it dominates leave.
    #[inline]
    pub fn push(&mut self, j: usize, v: f64) {
        while self.val.len() > self.head {
            let last = self.val[self.val.len() - 1];
            let dominated = if self.is_min { last >= v } else { last <= v };
            if !dominated {
                break;
            }
            self.val.pop();
            self.idx.pop();
        }
        if self.head > 64 && self.head * 2 > self.val.len() {
            self.idx.drain(..self.head);
            self.val.drain(..self.head);
            self.head = 0;
        }
        self.idx.push(j);
        self.val.push(v);
    }

    /// Drops samples with index below `lo`.
    #[inline]
    pub fn expire(&mut self, lo: usize) {
        while self.head < self.idx.len() && self.idx[self.head] < lo {
            self.head += 1;
        }
    }

    /// The window's min (max), or +∞ (−∞) when empty.
    #[inline]
    pub fn get(&self) -> f64 {
        if self.head < self.val.len() {
            self.val[self.head]
        } else if self.is_min {
            f64::INFINITY
        } else {
            f64::NEG_INFINITY
        }
    }
}

/// `out[k] = min (max) of x over k+a..=k+b`, the window cut at the end of x; empty → ±∞.
pub(crate) fn sliding(x: &[f64], a: usize, b: usize, is_min: bool) -> Vec<f64> {
    let n = x.len();
    let mut out = Vec::with_capacity(n);
    let mut dq = MonoDeque::new(is_min);
    let mut next = 0usize;
    for k in 0..n {
        let hi = k.saturating_add(b).min(n - 1);
        while next <= hi {
            dq.push(next, x[next]);
            next += 1;
        }
        dq.expire(k.saturating_add(a));
        out.push(dq.get());
    }
    out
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
    let prefix = if a > 0 { Some(sliding(phi, 0, a - 1, true)) } else { None };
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
                if is_min { w.fold(f64::INFINITY, |m, &v| m.min(v)) } else { w.fold(f64::NEG_INFINITY, |m, &v| m.max(v)) }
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
