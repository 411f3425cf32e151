//! A reverse-mode autodiff tape of dense matrix operations.
//!
//! Nodes live in one arena in topological order (every operand before its result); values and
//! gradients live in two flat buffers. [`Tape::reset`] keeps every buffer's capacity, so a
//! training step that builds the same graph again allocates nothing. Backward is one `match`
//! over [`Op`], walking the arena in reverse. Matrices are row-major, rows = samples.

use crate::Real;
#[cfg(target_arch = "x86_64")]
use crate::kernels::avx2;
use crate::kernels::{
    column_sums_acc, dense_forward, matmul, matmul_nt, matmul_nt_relu, matmul_tn_acc, relu_back_col_sums,
    relu_mask, wide,
};

/// A handle to a node of a tape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Var(usize);

/// The activation fused into a [`Op::Dense`] layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    /// None: `x W + b`.
    Identity,
    /// max(·, 0).
    Relu,
    /// 1 / (1 + e^−·).
    Sigmoid,
}

/// What produced a node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Op<T> {
    /// A value given from outside (an input or a parameter).
    Leaf,
    /// A fused layer `act(x · w + b)` (x m×k, w k×n, b 1×n).
    Dense(Var, Var, Var, Act),
    /// Matrix product `a (m×k) · b (k×n)`.
    MatMul(Var, Var),
    /// `a (m×n)` plus the row vector `b (1×n)` on every row.
    AddBias(Var, Var),
    /// max(a, 0).
    Relu(Var),
    /// 1 / (1 + e^−a).
    Sigmoid(Var),
    /// a + b (same shape).
    Add(Var, Var),
    /// a − b (same shape).
    Sub(Var, Var),
    /// a ⊙ b (same shape).
    Mul(Var, Var),
    /// a ⊙ a.
    Square(Var),
    /// Sum of all entries (1×1).
    Sum(Var),
    /// Mean of all entries (1×1).
    Mean(Var),
    /// c · a for a constant c.
    Scale(Var, T),
    /// Row-wise soft minimum with temperature τ: `−(1/τ) ln Σ_j e^{−τ a_ij}` (m×1).
    SoftMin(Var, T),
    /// Row-wise soft maximum with temperature τ (m×1).
    SoftMax(Var, T),
}

#[derive(Debug, Clone, Copy)]
struct Node<T> {
    rows: usize,
    cols: usize,
    off: usize,
    op: Op<T>,
    /// Whether any leaf below it asks for a gradient (data inputs do not).
    needs_grad: bool,
    /// How many operand slots of later nodes name it.
    uses: u32,
}

/// The tape: nodes, their values and (after [`Tape::backward`]) their gradients.
#[derive(Debug, Clone, Default)]
pub struct Tape<T> {
    nodes: Vec<Node<T>>,
    /// Values; only `..used` belong to the current graph (the rest is kept for reuse).
    vals: Vec<T>,
    used: usize,
    grads: Vec<T>,
    /// Scratch of the runtime-shape `aᵀ·dc` kernel.
    scratch: Vec<T>,
    /// Per node in backward: whether its gradient buffer has been cleared for this graph.
    cleared: Vec<bool>,
    /// Per ReLU [`Op::Dense`] node in backward: whether its consumer already turned its gradient
    /// into the pre-activation's and added the bias gradient (see [`Tape::backward`]).
    premasked: Vec<bool>,
}

/// The operands of an operation (at most three).
fn operands<T>(op: &Op<T>) -> [Option<Var>; 3] {
    match *op {
        Op::Leaf => [None; 3],
        Op::Dense(x, w, b, _) => [Some(x), Some(w), Some(b)],
        Op::MatMul(a, b) | Op::AddBias(a, b) | Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) => {
            [Some(a), Some(b), None]
        }
        Op::Relu(a)
        | Op::Sigmoid(a)
        | Op::Square(a)
        | Op::Sum(a)
        | Op::Mean(a)
        | Op::Scale(a, _)
        | Op::SoftMin(a, _)
        | Op::SoftMax(a, _) => [Some(a), None, None],
    }
}

/// The operands whose whole gradient buffer an operation's backward writes element by element
/// (each element once per use of the operand), so their first contribution is stored instead of
/// added to a cleared buffer: a layer's input, a product's left factor, and the operands of the
/// element-wise operations. The others (weights, biases, soft extrema) accumulate into a cleared
/// buffer.
fn stored<T>(op: &Op<T>) -> [Option<Var>; 2] {
    match *op {
        Op::Dense(x, w, b, _) if x != w && x != b => [Some(x), None],
        Op::MatMul(a, b) | Op::AddBias(a, b) if a != b => [Some(a), None],
        Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) => [Some(a), Some(b)],
        Op::Relu(a) | Op::Sigmoid(a) | Op::Square(a) | Op::Sum(a) | Op::Mean(a) | Op::Scale(a, _) => {
            [Some(a), None]
        }
        _ => [None; 2],
    }
}

/// `g = f(d)` element by element on a buffer's first contribution (`add = false`), else `g += f(d)`.
#[inline(always)]
fn put<T: Real>(g: &mut [T], d: &[T], add: bool, f: impl Fn(T) -> T) {
    if add {
        g.iter_mut().zip(d).for_each(|(g, &d)| *g += f(d));
    } else {
        g.iter_mut().zip(d).for_each(|(g, &d)| *g = f(d));
    }
}

/// [`put`] of the products `d ⊙ x`.
#[inline(always)]
fn put2<T: Real>(g: &mut [T], d: &[T], x: &[T], add: bool) {
    if add {
        g.iter_mut().zip(d).zip(x).for_each(|((g, &d), &x)| *g += d * x);
    } else {
        g.iter_mut().zip(d).zip(x).for_each(|((g, &d), &x)| *g = d * x);
    }
}

/// Partial sums of [`lane_sum`].
const SUM_LANES: usize = 8;

/// Σ v in [`SUM_LANES`] interleaved partial sums (v[i] into sum i mod 8, each in index order),
/// combined as ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7)): eight short chains instead
/// of one long one, in an order fixed by the code (so every build gives the same bits), and
/// closer to the exact sum than one running total.
fn lane_sum<T: Real>(v: &[T]) -> T {
    wide(|| lane_sum_body(v))
}

/// [`lane_sum`]'s body.
#[inline(always)]
fn lane_sum_body<T: Real>(v: &[T]) -> T {
    let mut s = [T::ZERO; SUM_LANES];
    let mut chunks = v.chunks_exact(SUM_LANES);
    for c in &mut chunks {
        for i in 0..SUM_LANES {
            s[i] += c[i];
        }
    }
    for (s, &x) in s.iter_mut().zip(chunks.remainder()) {
        *s += x;
    }
    ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]))
}

impl<T: Real> Tape<T> {
    /// An empty tape.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets every node, keeping the buffers' capacity.
    pub fn reset(&mut self) {
        self.nodes.clear();
        self.used = 0;
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the tape has no nodes.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// (rows, cols) of a node.
    pub fn shape(&self, v: Var) -> (usize, usize) {
        let n = &self.nodes[v.0];
        (n.rows, n.cols)
    }

    /// A node's value.
    pub fn value(&self, v: Var) -> &[T] {
        let n = &self.nodes[v.0];
        &self.vals[n.off..n.off + n.rows * n.cols]
    }

    /// A node's gradient after [`Tape::backward`]; for a [`Op::Dense`] node, the gradient at its
    /// pre-activation (backward reuses the buffer), for every other node the gradient of its value.
    pub fn grad(&self, v: Var) -> &[T] {
        let n = &self.nodes[v.0];
        &self.grads[n.off..n.off + n.rows * n.cols]
    }

    /// Appends a node whose value every op then writes in full (so the buffer is not cleared).
    fn push(&mut self, rows: usize, cols: usize, op: Op<T>) -> Var {
        let needs_grad = match op {
            Op::Leaf => true,
            _ => operands(&op).into_iter().flatten().any(|v| self.nodes[v.0].needs_grad),
        };
        let off = self.used;
        self.used += rows * cols;
        if self.vals.len() < self.used {
            self.vals.resize(self.used, T::ZERO);
        }
        for o in operands(&op).into_iter().flatten() {
            self.nodes[o.0].uses += 1;
        }
        self.nodes.push(Node { rows, cols, off, op, needs_grad, uses: 0 });
        Var(self.nodes.len() - 1)
    }

    fn range(&self, v: Var) -> core::ops::Range<usize> {
        let n = &self.nodes[v.0];
        n.off..n.off + n.rows * n.cols
    }

    /// A leaf with the given values (row-major, rows × cols).
    pub fn leaf(&mut self, rows: usize, cols: usize, values: &[T]) -> Var {
        assert_eq!(values.len(), rows * cols, "leaf values must be rows × cols");
        let v = self.push(rows, cols, Op::Leaf);
        let r = self.range(v);
        self.vals[r].copy_from_slice(values);
        v
    }

    /// A leaf filled by `fill` (e.g. gathering a batch straight into the tape).
    pub fn leaf_with(&mut self, rows: usize, cols: usize, fill: impl FnOnce(&mut [T])) -> Var {
        let v = self.push(rows, cols, Op::Leaf);
        let r = self.range(v);
        fill(&mut self.vals[r]);
        v
    }

    /// A leaf that needs no gradient (data): backward skips everything only it feeds.
    pub fn input_with(&mut self, rows: usize, cols: usize, fill: impl FnOnce(&mut [T])) -> Var {
        let v = self.leaf_with(rows, cols, fill);
        self.nodes[v.0].needs_grad = false;
        v
    }

    /// Whether backward computes a gradient for `v`.
    pub fn needs_grad(&self, v: Var) -> bool {
        self.nodes[v.0].needs_grad
    }

    /// The fused layer `act(x · w + b)`: one node instead of three, one pass over its output.
    pub fn dense(&mut self, x: Var, w: Var, b: Var, act: Act) -> Var {
        let ((m, k), (k2, n)) = (self.shape(x), self.shape(w));
        assert_eq!(k, k2, "dense inner dimensions");
        assert_eq!(self.shape(b), (1, n), "bias must be 1 × cols");
        let v = self.push(m, n, Op::Dense(x, w, b, act));
        let (rx, rw, rb, rv) = (self.range(x), self.range(w), self.range(b), self.range(v));
        let (src, dst) = self.vals.split_at_mut(rv.start);
        let out = &mut dst[..m * n];
        dense_forward(&src[rx], &src[rw], &src[rb], out, m, k, n, act);
        v
    }

    fn unary(&mut self, a: Var, op: Op<T>, f: impl Fn(T) -> T) -> Var {
        let (r, c) = self.shape(a);
        let v = self.push(r, c, op);
        let (ra, rv) = (self.range(a), self.range(v));
        let (src, dst) = self.vals.split_at_mut(rv.start);
        wide(|| dst[..rv.len()].iter_mut().zip(&src[ra]).for_each(|(d, s)| *d = f(*s)));
        v
    }

    fn binary(&mut self, a: Var, b: Var, op: Op<T>, f: impl Fn(T, T) -> T) -> Var {
        let (r, c) = self.shape(a);
        assert_eq!((r, c), self.shape(b), "elementwise operands must have one shape");
        let v = self.push(r, c, op);
        let (ra, rb, rv) = (self.range(a), self.range(b), self.range(v));
        let (src, dst) = self.vals.split_at_mut(rv.start);
        wide(|| {
            dst[..rv.len()].iter_mut().zip(&src[ra]).zip(&src[rb]).for_each(|((d, x), y)| *d = f(*x, *y))
        });
        v
    }

    /// a · b.
    pub fn matmul(&mut self, a: Var, b: Var) -> Var {
        let ((m, k), (k2, n)) = (self.shape(a), self.shape(b));
        assert_eq!(k, k2, "matmul inner dimensions");
        let v = self.push(m, n, Op::MatMul(a, b));
        let (ra, rb, rv) = (self.range(a), self.range(b), self.range(v));
        let (src, dst) = self.vals.split_at_mut(rv.start);
        matmul(&src[ra], &src[rb], &mut dst[..m * n], m, k, n);
        v
    }

    /// a + bias on every row.
    pub fn add_bias(&mut self, a: Var, bias: Var) -> Var {
        let (m, n) = self.shape(a);
        assert_eq!(self.shape(bias), (1, n), "bias must be 1 × cols");
        let v = self.push(m, n, Op::AddBias(a, bias));
        let (ra, rb, rv) = (self.range(a), self.range(bias), self.range(v));
        let (src, dst) = self.vals.split_at_mut(rv.start);
        for (drow, arow) in dst[..m * n].chunks_exact_mut(n).zip(src[ra].chunks_exact(n)) {
            for ((d, x), b) in drow.iter_mut().zip(arow).zip(&src[rb.clone()]) {
                *d = *x + *b;
            }
        }
        v
    }

    /// max(a, 0).
    pub fn relu(&mut self, a: Var) -> Var {
        self.unary(a, Op::Relu(a), |x| if x > T::ZERO { x } else { T::ZERO })
    }

    /// The logistic sigmoid.
    pub fn sigmoid(&mut self, a: Var) -> Var {
        self.unary(a, Op::Sigmoid(a), T::sigmoid)
    }

    /// a + b.
    pub fn add(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, Op::Add(a, b), |x, y| x + y)
    }

    /// a − b.
    pub fn sub(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, Op::Sub(a, b), |x, y| x - y)
    }

    /// a ⊙ b.
    pub fn mul(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, Op::Mul(a, b), |x, y| x * y)
    }

    /// a ⊙ a.
    pub fn square(&mut self, a: Var) -> Var {
        self.unary(a, Op::Square(a), |x| x * x)
    }

    /// c · a.
    pub fn scale(&mut self, a: Var, c: T) -> Var {
        self.unary(a, Op::Scale(a, c), |x| c * x)
    }

    /// Σ a (1×1).
    pub fn sum(&mut self, a: Var) -> Var {
        let s = lane_sum(self.value(a));
        let v = self.push(1, 1, Op::Sum(a));
        let r = self.range(v);
        self.vals[r.start] = s;
        v
    }

    /// mean(a) (1×1).
    pub fn mean(&mut self, a: Var) -> Var {
        let n = self.value(a).len();
        let s = lane_sum(self.value(a));
        let v = self.push(1, 1, Op::Mean(a));
        let r = self.range(v);
        self.vals[r.start] = s / T::from_f64(n as f64);
        v
    }

    /// Row-wise soft minimum (temperature τ > 0).
    pub fn softmin(&mut self, a: Var, tau: T) -> Var {
        self.soft(a, tau, true)
    }

    /// Row-wise soft maximum (temperature τ > 0).
    pub fn softmax(&mut self, a: Var, tau: T) -> Var {
        self.soft(a, tau, false)
    }

    fn soft(&mut self, a: Var, tau: T, min: bool) -> Var {
        let (m, n) = self.shape(a);
        let op = if min { Op::SoftMin(a, tau) } else { Op::SoftMax(a, tau) };
        let v = self.push(m, 1, op);
        let (ra, rv) = (self.range(a), self.range(v));
        let sign = if min { T::ONE } else { -T::ONE };
        for i in 0..m {
            let row = &self.vals[ra.start + i * n..ra.start + (i + 1) * n];
            // s = sign · (m0 − ln Σ e^{−τ (sign·x − m0)} / τ), m0 = min of sign·x.
            let m0 = row.iter().map(|&x| sign * x).fold(row[0] * sign, |p, q| if q < p { q } else { p });
            let sum = row.iter().fold(T::ZERO, |s, &x| s + (-(tau * (sign * x - m0))).exp());
            self.vals[rv.start + i] = sign * (m0 - sum.ln() / tau);
        }
        v
    }

    /// Fills every gradient by reverse accumulation from `out` (seeded with 1 everywhere, so
    /// a 1×1 loss gives its gradient). A ReLU layer read only by the [`Op::Dense`] layer just
    /// above it gets its pre-activation's and its bias's gradients in that layer's product
    /// store, one pass instead of two, the same bits. (Over 80 lines on purpose: one arm per
    /// operation, each calling its kernel.)
    pub fn backward(&mut self, out: Var) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the core has AVX2 (asked just above), the one requirement of the call.
            return unsafe { self.backward_avx2(out) };
        }
        self.backward_body(out)
    }

    /// [`Tape::backward`] compiled for AVX2 (the body inlined here; a closure through [`wide`]
    /// is too large to be inlined, so this one has its own twin).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    fn backward_avx2(&mut self, out: Var) {
        self.backward_body(out)
    }

    /// [`Tape::backward`]'s body (its element-by-element arms compiled for AVX2 where the core
    /// has it; the products and sums run their own kernels). (Over 80 lines on purpose: one
    /// dispatcher, an arm per operation, so that every arm is compiled in the AVX2 twin; an arm
    /// moved into a function of its own would leave it.)
    #[inline(always)]
    fn backward_body(&mut self, out: Var) {
        // Each gradient buffer is cleared when its node first receives a gradient (its first
        // consumer in reverse order), not all at once: the cleared lines are then in cache for
        // the accumulation that follows. A node that receives none passes none on.
        if self.grads.len() < self.used {
            self.grads.resize(self.used, T::ZERO);
        }
        self.cleared.clear();
        self.cleared.resize(self.nodes.len(), false);
        self.premasked.clear();
        self.premasked.resize(self.nodes.len(), false);
        let r = self.range(out);
        self.grads[r].iter_mut().for_each(|g| *g = T::ONE);
        self.cleared[out.0] = true;
        for i in (0..=out.0).rev() {
            let node = self.nodes[i];
            if !node.needs_grad || !self.cleared[i] {
                continue;
            }
            // Operands whose whole gradient this node's arm writes element by element (see
            // `stored`): on their first contribution the arm stores instead of adding, so those
            // buffers are never cleared. Every other operand is cleared here before its first.
            let stored = stored(&node.op);
            for o in operands(&node.op).into_iter().flatten() {
                if !stored.contains(&Some(o)) && self.nodes[o.0].needs_grad && !self.cleared[o.0] {
                    let ro = self.range(o);
                    self.grads[ro].iter_mut().for_each(|g| *g = T::ZERO);
                    self.cleared[o.0] = true;
                }
            }
            // Whether a layer's input or a product's left factor already holds a gradient (one
            // that is also another operand was cleared above: it is added to).
            let add = match node.op {
                Op::Dense(x, ..) | Op::MatMul(x, _) => stored[0] != Some(x) || self.first_use(x),
                _ => false,
            };
            let rv = node.off..node.off + node.rows * node.cols;
            match node.op {
                Op::Leaf => {}
                Op::Dense(x, w, b, act) => {
                    let ((m, k), n) = (self.shape(x), node.cols);
                    let (rx, rw, rb) = (self.range(x), self.range(w), self.range(b));
                    // The gradient at the pre-activation, in place of the output's (which
                    // nothing reads after this node).
                    let (g_lo, g_hi) = self.grads.split_at_mut(rv.start);
                    let dpre = &mut g_hi[..rv.len()];
                    let y = &self.vals[rv.clone()];
                    let bias_grad = self.nodes[b.0].needs_grad;
                    let mut bias_done = false;
                    match act {
                        Act::Identity => {}
                        // Done by this layer's consumer (below), the bias gradient with it.
                        Act::Relu if self.premasked[i] => bias_done = true,
                        // The mask and the bias gradient in one pass.
                        Act::Relu if bias_grad => {
                            relu_back_col_sums(dpre, y, &mut g_lo[rb.clone()], m, n);
                            bias_done = true;
                        }
                        Act::Relu => relu_mask(dpre, y),
                        Act::Sigmoid => dpre.iter_mut().zip(y).for_each(|(g, &y)| *g = *g * y * (T::ONE - y)),
                    }
                    let dpre = &*dpre;
                    if self.nodes[w.0].needs_grad {
                        let (x, gw) = (&self.vals[rx.clone()], &mut g_lo[rw.clone()]);
                        matmul_tn_acc(x, dpre, gw, m, k, n, &mut self.scratch);
                    }
                    if bias_grad && !bias_done {
                        column_sums_acc(dpre, &mut g_lo[rb], m, n);
                    }
                    // A ReLU layer feeding only this one, just below it, gets its pre-activation's
                    // gradient and its bias's in this product's store: nothing runs between the
                    // two arms, so every sum is added in the same order as unfused.
                    let relu_below = match self.nodes[x.0].op {
                        Op::Dense(_, _, hb, Act::Relu)
                            if x.0 + 1 == i && self.nodes[x.0].uses == 1 && !add =>
                        {
                            Some(hb)
                        }
                        _ => None,
                    };
                    if let Some(hb) = relu_below.filter(|_| self.nodes[x.0].needs_grad) {
                        let hn = self.nodes[hb.0];
                        let (rhb, hb_grad) = (hn.off..hn.off + hn.cols, hn.needs_grad);
                        if hb_grad && !self.cleared[hb.0] {
                            g_lo[rhb.clone()].iter_mut().for_each(|g| *g = T::ZERO);
                            self.cleared[hb.0] = true;
                        }
                        // The bias is an operand of x's layer, so its buffer lies before x's.
                        let (below, from_x) = g_lo.split_at_mut(rx.start);
                        let db = hb_grad.then(|| &mut below[rhb]);
                        let y = &self.vals[rx.clone()];
                        matmul_nt_relu(dpre, &self.vals[rw], y, &mut from_x[..rx.len()], db, m, n, k);
                        self.premasked[x.0] = true;
                    } else if self.nodes[x.0].needs_grad {
                        matmul_nt(dpre, &self.vals[rw], &mut g_lo[rx], m, n, k, add);
                    }
                }
                Op::MatMul(a, b) => {
                    let ((m, k), (_, n)) = (self.shape(a), self.shape(b));
                    let (ra, rb) = (self.range(a), self.range(b));
                    // dA += dC · Bᵀ, dB += Aᵀ · dC. Operands come before the result.
                    let (g_lo, g_hi) = self.grads.split_at_mut(rv.start);
                    let dc = &g_hi[..m * n];
                    if self.nodes[a.0].needs_grad {
                        matmul_nt(dc, &self.vals[rb.clone()], &mut g_lo[ra.clone()], m, n, k, add);
                    }
                    if self.nodes[b.0].needs_grad {
                        matmul_tn_acc(&self.vals[ra], dc, &mut g_lo[rb], m, k, n, &mut self.scratch);
                    }
                }
                Op::AddBias(a, b) => {
                    let n = node.cols;
                    let add_a = stored[0] != Some(a) || self.first_use(a);
                    let (ra, rb) = (self.range(a), self.range(b));
                    let (g_lo, g_hi) = self.grads.split_at_mut(rv.start);
                    put(&mut g_lo[ra], &g_hi[..rv.len()], add_a, |d| d);
                    for drow in g_hi[..rv.len()].chunks_exact(n) {
                        for (gb, d) in g_lo[rb.clone()].iter_mut().zip(drow) {
                            *gb += *d;
                        }
                    }
                }
                Op::Relu(a) => self.back_unary(a, rv, |x, _y, g| if x > T::ZERO { g } else { T::ZERO }),
                Op::Sigmoid(a) => self.back_unary(a, rv, |_x, y, g| g * y * (T::ONE - y)),
                Op::Square(a) => self.back_unary(a, rv, |x, _y, g| g * (x + x)),
                Op::Scale(a, c) => self.back_unary(a, rv, |_x, _y, g| g * c),
                Op::Add(a, b) | Op::Sub(a, b) => {
                    let neg = matches!(node.op, Op::Sub(..));
                    let (ra, rb) = (self.range(a), self.range(b));
                    // a's contribution before b's, as always: with a = b, b's adds to a's.
                    let add_a = self.first_use(a);
                    let add_b = self.first_use(b);
                    let (g_lo, g_hi) = self.grads.split_at_mut(rv.start);
                    let d = &g_hi[..rv.len()];
                    put(&mut g_lo[ra], d, add_a, |d| d);
                    match (neg, add_b) {
                        (false, _) => put(&mut g_lo[rb], d, add_b, |d| d),
                        (true, true) => g_lo[rb].iter_mut().zip(d).for_each(|(g, &d)| *g -= d),
                        // 0 − d, the subtraction from a cleared buffer (the same bits, −0 too).
                        (true, false) => put(&mut g_lo[rb], d, false, |d| T::ZERO - d),
                    }
                }
                Op::Mul(a, b) => {
                    let (ra, rb) = (self.range(a), self.range(b));
                    let add_a = self.first_use(a);
                    let add_b = self.first_use(b);
                    let (g_lo, g_hi) = self.grads.split_at_mut(rv.start);
                    let d = &g_hi[..rv.len()];
                    let (x, y) = (&self.vals[ra.clone()], &self.vals[rb.clone()]);
                    put2(&mut g_lo[ra], d, y, add_a);
                    put2(&mut g_lo[rb], d, x, add_b);
                }
                Op::Sum(a) | Op::Mean(a) => {
                    let ra = self.range(a);
                    let mut d = self.grads[rv.start];
                    if matches!(node.op, Op::Mean(..)) {
                        d = d / T::from_f64(ra.len() as f64);
                    }
                    if self.first_use(a) {
                        self.grads[ra].iter_mut().for_each(|g| *g += d);
                    } else {
                        self.grads[ra].iter_mut().for_each(|g| *g = d);
                    }
                }
                Op::SoftMin(a, tau) | Op::SoftMax(a, tau) => {
                    let sign = if matches!(node.op, Op::SoftMin(..)) { T::ONE } else { -T::ONE };
                    let (m, n) = self.shape(a);
                    let ra = self.range(a);
                    for i in 0..m {
                        let (s, d) = (self.vals[rv.start + i], self.grads[rv.start + i]);
                        for j in 0..n {
                            let x = self.vals[ra.start + i * n + j];
                            self.grads[ra.start + i * n + j] += d * (-(tau * sign * (x - s))).exp();
                        }
                    }
                }
            }
        }
        // Nodes no gradient reached (e.g. a parameter the loss does not use) read as zero.
        for (i, node) in self.nodes.iter().enumerate() {
            if node.needs_grad && !self.cleared[i] {
                self.grads[node.off..node.off + node.rows * node.cols].iter_mut().for_each(|g| *g = T::ZERO);
            }
        }
    }

    /// Whether `v`'s gradient buffer already holds a contribution (so the next one adds to it);
    /// marks it as holding one.
    #[inline(always)]
    fn first_use(&mut self, v: Var) -> bool {
        core::mem::replace(&mut self.cleared[v.0], true)
    }

    #[inline(always)]
    fn back_unary(&mut self, a: Var, rv: core::ops::Range<usize>, f: impl Fn(T, T, T) -> T) {
        let add = self.first_use(a);
        let ra = self.range(a);
        let (g_lo, g_hi) = self.grads.split_at_mut(rv.start);
        let (x, y) = (&self.vals[ra.clone()], &self.vals[rv.clone()]);
        let items = g_lo[ra].iter_mut().zip(&g_hi[..rv.len()]).zip(x).zip(y);
        if add {
            items.for_each(|(((ga, &g), &xa), &yv)| *ga += f(xa, yv, g));
        } else {
            items.for_each(|(((ga, &g), &xa), &yv)| *ga = f(xa, yv, g));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_sum_is_the_sum_at_every_length_and_remainder() {
        for n in (0..40).chain([255, 256, 1024, 25_100]) {
            let v: Vec<f32> = (0..n).map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.013).collect();
            let exact: f64 = v.iter().map(|&x| f64::from(x)).sum();
            let got = f64::from(lane_sum(&v));
            assert!(
                (got - exact).abs() <= 1e-6 * (1.0 + v.iter().map(|x| x.abs() as f64).sum::<f64>()),
                "n = {n}"
            );
        }
        // The order is the documented one: lanes by index mod 8, combined pairwise.
        let v: Vec<f64> = (0..11).map(|i| 2f64.powi(i * 5)).collect();
        let s: Vec<f64> = (0..8).map(|l| v.iter().skip(l).step_by(8).fold(0.0, |s, &x| s + x)).collect();
        assert_eq!(lane_sum(&v), ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7])));
    }

    /// A reused tape gives the gradients of a fresh one: buffers cleared on first use, a
    /// parameter the loss does not reach reads zero, nothing left from the previous graph.
    #[test]
    fn a_reused_tape_gives_a_fresh_tapes_gradients() {
        let build = |t: &mut Tape<f64>, scale: f64| {
            t.reset();
            let x = t.input_with(3, 2, |d| d.iter_mut().enumerate().for_each(|(i, v)| *v = i as f64 - 2.0));
            let w = t.leaf(2, 2, &[0.5 * scale, -1.0, 2.0, 0.25]);
            let b = t.leaf(1, 2, &[0.1, -0.3]);
            let unused = t.leaf(1, 2, &[3.0, 4.0]);
            let h = t.dense(x, w, b, Act::Relu);
            let sq = t.square(h);
            let loss = t.mean(sq);
            t.backward(loss);
            [w, b, unused].map(|v| t.grad(v).to_vec())
        };
        let mut reused = Tape::new();
        build(&mut reused, 7.0);
        // A first graph with other weights, so its gradients sit in every buffer.
        let again = build(&mut reused, 1.0);
        let fresh = build(&mut Tape::new(), 1.0);
        assert_eq!(again, fresh);
        assert_eq!(fresh[2], vec![0.0, 0.0], "an unused parameter's gradient is zero");
        assert!(fresh[0].iter().any(|&g| g != 0.0));
    }

    /// Stored first contributions: an operand used twice by one node (x ⊙ x, x + x, x − x), or
    /// first reached as the right side of a difference, gets the summed gradient.
    #[test]
    fn first_contributions_stored_give_the_summed_gradients() {
        let mut t: Tape<f64> = Tape::new();
        let xs = [0.5, -1.5, 2.0, -0.25];
        let x = t.leaf(2, 2, &xs);
        let y = t.leaf(2, 2, &[1.0, 2.0, 3.0, 4.0]);
        let sq = t.mul(x, x);
        let twice = t.add(x, x);
        let none = t.sub(x, x);
        let neg = t.sub(y, x);
        let parts = [sq, twice, none, neg].map(|v| t.sum(v));
        let (a, b) = (t.add(parts[0], parts[1]), t.add(parts[2], parts[3]));
        let loss = t.add(a, b);
        t.backward(loss);
        // d/dx: 2x (x ⊙ x) + 2 (x + x) + 0 (x − x) − 1 (y − x); d/dy: 1.
        let want: Vec<f64> = xs.iter().map(|&v| 2.0 * v + 2.0 - 1.0).collect();
        assert_eq!(t.grad(x), &want[..]);
        assert_eq!(t.grad(y), &[1.0; 4]);

        // A product of a matrix with itself, the matrix also reached before: d/dA Σ(A·A) + Σ A
        // = 1·(Aᵀ row sums, column sums) + 1, every contribution added.
        let mut t: Tape<f64> = Tape::new();
        let a = t.leaf(2, 2, &[1.0, 2.0, 3.0, 4.0]);
        let sq = t.matmul(a, a);
        let (s1, s2) = (t.sum(sq), t.sum(a));
        let loss = t.add(s1, s2);
        t.backward(loss);
        // ∂/∂a_ij Σ_kl (AA)_kl = Σ_l a_jl + Σ_k a_ki (row sum j plus column sum i).
        let (rows, cols) = ([3.0, 7.0], [4.0, 6.0]);
        let want: Vec<f64> = (0..4).map(|e| rows[e % 2] + cols[e / 2] + 1.0).collect();
        assert_eq!(t.grad(a), &want[..]);
    }

    /// A ReLU layer read only by the layer just above it gets its gradients from that layer's
    /// store (the fusion): a node between the two takes the unfused path with the same bits, a
    /// bias with no gradient fuses the mask alone with the same bits, and a second reader of
    /// the layer takes the unfused path (its contribution reaches the layer's gradient).
    #[test]
    fn the_relu_backward_fused_into_the_next_layer_gives_the_unfused_bits() {
        use crate::kernels::tests::data;
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let (m, nx) = (37, 3);
        for d in [1usize, 2, 4, 3] {
            // 0: fused; 1: a node between the layers; 2: the hidden layer also summed; 3: the
            // hidden bias a constant (no gradient, so the mask alone in the store).
            let mut runs = Vec::new();
            for case in 0..4 {
                let mut t: Tape<f32> = Tape::new();
                let x = t.input_with(m, nx, |v| v.copy_from_slice(&data(m * nx, 1)));
                let w1 = t.leaf(nx, 32, &data(nx * 32, 2));
                let b1 = if case == 3 {
                    t.input_with(1, 32, |v| v.copy_from_slice(&data(32, 3)))
                } else {
                    t.leaf(1, 32, &data(32, 3))
                };
                let w2 = t.leaf(32, d, &data(32 * d, 4));
                let b2 = t.leaf(1, d, &data(d, 5));
                let h = t.dense(x, w1, b1, Act::Relu);
                let between = (case == 1).then(|| t.scale(b2, 1.0));
                let z = t.dense(h, w2, b2, Act::Sigmoid);
                let mut loss = t.sum(z);
                if case == 2 {
                    let sh = t.sum(h);
                    loss = t.add(loss, sh);
                }
                if let Some(v) = between {
                    let sv = t.sum(v);
                    let zero = t.scale(sv, 0.0);
                    loss = t.add(loss, zero);
                }
                t.backward(loss);
                let fused = t.premasked[h.0];
                assert_eq!(fused, case == 0 || case == 3, "d = {d}, case {case}: fused {fused}");
                runs.push([w1, b1, w2, b2, h].map(|v| bits(t.grad(v))));
            }
            assert_eq!(runs[0], runs[1], "d = {d}: fused vs a node between");
            assert_eq!(runs[0][..1], runs[3][..1], "d = {d}: the hidden weights without the bias");
            assert_eq!(runs[0][2..], runs[3][2..], "d = {d}: the rest without the bias");
            // A second reader adds 1 to h's gradient before the mask: a different (checked) path.
            assert_ne!(runs[0][4], runs[2][4], "d = {d}: the second reader reached h");
        }
    }

    /// The AVX2 build of the backward pass and of the partial sums gives the plain build's
    /// bits, on a graph through every element-by-element arm.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_backward_and_sums_equal_the_plain_builds_bit_for_bit() {
        if !avx2() {
            eprintln!("no AVX2 on this core: only the plain builds run here");
            return;
        }
        let build = |t: &mut Tape<f32>| {
            let val = |i: usize| ((i * 37 % 101) as f32 - 50.0) * 0.037;
            let x = t.input_with(37, 3, |d| d.iter_mut().enumerate().for_each(|(i, v)| *v = val(i)));
            let y = t.input_with(37, 3, |d| d.iter_mut().enumerate().for_each(|(i, v)| *v = val(i + 7)));
            let w = t.leaf(3, 3, &[0.5, -1.0, 2.0, 0.25, 0.7, -0.2, 1.1, -0.9, 0.3]);
            let b = t.leaf(1, 3, &[0.1, -0.3, 0.2]);
            let h = t.dense(x, w, b, Act::Sigmoid);
            let p = t.matmul(h, w);
            let q = t.add_bias(p, b);
            let r = t.relu(q);
            let s = t.sigmoid(r);
            let d = t.sub(s, y);
            let e = t.mul(d, h);
            let f = t.add(e, x);
            let g = t.scale(f, 0.3);
            let sq = t.square(g);
            let total = t.sum(sq);
            let mean = t.mean(sq);
            let loss = t.add(total, mean);
            (loss, [w, b])
        };
        let (mut plain, mut fast) = (Tape::new(), Tape::new());
        let (l1, params) = build(&mut plain);
        let (l2, _) = build(&mut fast);
        plain.backward_body(l1);
        // SAFETY: the core has AVX2 (checked above).
        unsafe { fast.backward_avx2(l2) };
        for v in params {
            assert_eq!(plain.grad(v), fast.grad(v));
            assert!(plain.grad(v).iter().any(|&g| g != 0.0));
        }
        for n in [0usize, 5, 8, 255, 1024, 1031] {
            let v: Vec<f32> =
                (0..n).map(|i| ((i * 37 % 101) as f32 - 50.0) * [1e3, 1.0, 1e-3][i % 3]).collect();
            assert_eq!(lane_sum(&v).to_bits(), lane_sum_body(&v).to_bits(), "n = {n}");
        }
    }
}
