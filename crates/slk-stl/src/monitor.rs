//! Online monitoring: push one sample at a time; each time index's robustness is final as soon
//! as the samples its horizon needs have arrived, and equals the offline value. Every operator
//! keeps O(window) state and does O(1) amortised work per sample.

use std::collections::VecDeque;

use crate::ast::Formula;
use crate::compile::{Op, Program, compile};
use crate::error::{Error, Result};
use crate::trace::Params;
use crate::window::{MonoDeque, UntilAgg, UntilQueue};

#[derive(Debug, Clone)]
enum State {
    Plain,
    Window {
        dq: MonoDeque,
        seen: usize,
    },
    Until {
        prefix: MonoDeque,
        phi_hist: VecDeque<f64>,
        phi_fed: usize,
        queue: UntilQueue,
        q_lo: usize,
        seen: usize,
    },
}

#[derive(Debug, Clone)]
struct Node {
    /// Values produced and not yet taken by the parent.
    out: VecDeque<f64>,
    /// Number of values produced so far (= index of the next one).
    produced: usize,
    state: State,
}

/// An online monitor of one formula over a stream of samples of named signals.
#[derive(Debug, Clone)]
pub struct Monitor {
    prog: Program,
    names: Vec<String>,
    nodes: Vec<Node>,
    samples: usize,
    values: Vec<f64>,
    /// Raw samples from index `raw_base` on, kept for the interval of pending indices.
    raw: VecDeque<Vec<f64>>,
    raw_base: usize,
}

impl Monitor {
    /// A monitor of `f` over samples whose values come in the order of `signals`.
    pub fn new<S: AsRef<str>>(f: &Formula, signals: &[S], params: &Params) -> Result<Monitor> {
        let names: Vec<String> = signals.iter().map(|s| s.as_ref().to_string()).collect();
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return Err(Error::DuplicateColumn(n.clone()));
            }
        }
        let prog = compile(f, &names, params)?;
        let nodes = prog
            .ops
            .iter()
            .map(|op| Node {
                out: VecDeque::new(),
                produced: 0,
                state: match op {
                    Op::Always(..) => State::Window { dq: MonoDeque::new(true), seen: 0 },
                    Op::Eventually(..) => State::Window { dq: MonoDeque::new(false), seen: 0 },
                    Op::Until(..) => State::Until {
                        prefix: MonoDeque::new(true),
                        phi_hist: VecDeque::new(),
                        phi_fed: 0,
                        queue: UntilQueue::default(),
                        q_lo: 0,
                        seen: 0,
                    },
                    _ => State::Plain,
                },
            })
            .collect();
        Ok(Monitor { prog, names, nodes, samples: 0, values: Vec::new(), raw: VecDeque::new(), raw_base: 0 })
    }

    /// Samples pushed so far.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Final robustness values, for time indices 0, 1, … in order.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// Pushes the next sample (one value per signal, in the monitor's order); returns how many
    /// time indices became final.
    pub fn push(&mut self, sample: &[f64]) -> Result<usize> {
        if sample.len() != self.names.len() {
            return Err(Error::SampleWidth { got: sample.len(), expected: self.names.len() });
        }
        if let Some(i) = sample.iter().position(|v| !v.is_finite()) {
            return Err(Error::SampleNonFinite(self.names[i].clone()));
        }
        // A predicate that overflows on this sample refuses it, as the offline evaluator
        // refuses the trace; the monitor is left as it was.
        let cols: Vec<&[f64]> = sample.iter().map(core::slice::from_ref).collect();
        for op in &self.prog.ops {
            if let Op::Pred { lhs, rhs, flip, text } = op {
                let (l, r) = (lhs.eval(&cols, 0), rhs.eval(&cols, 0));
                if !(if *flip { r - l } else { l - r }).is_finite() {
                    return Err(Error::Overflow { predicate: text.clone(), index: self.samples });
                }
            }
        }
        let before = self.values.len();
        self.step(Some(sample));
        self.samples += 1;
        self.raw.push_back(sample.to_vec());
        self.trim_raw();
        Ok(self.values.len() - before)
    }

    /// Ends the stream: every remaining index is evaluated with its windows cut at the end, as
    /// the offline evaluator does; returns all values.
    pub fn finish(mut self) -> Vec<f64> {
        self.step(None);
        self.values
    }

    /// The earliest time index not yet final, with the interval its robustness must lie in
    /// whatever samples come next (`None` when every pushed index is final).
    pub fn pending(&self) -> Option<(usize, (f64, f64))> {
        let k = self.values.len();
        if k >= self.samples {
            return None;
        }
        Some((k, self.interval(self.prog.root(), k)))
    }

    fn trim_raw(&mut self) {
        while self.raw_base < self.values.len() && !self.raw.is_empty() {
            self.raw.pop_front();
            self.raw_base += 1;
        }
    }

    /// Interval semantics over the known samples. A time index not yet pushed may hold any
    /// value, or not exist at all if the stream ends: (−∞, +∞) for every node there.
    fn interval(&self, node: usize, i: usize) -> (f64, f64) {
        const ALL: (f64, f64) = (f64::NEG_INFINITY, f64::INFINITY);
        if i >= self.samples {
            return ALL;
        }
        match &self.prog.ops[node] {
            Op::True => (f64::INFINITY, f64::INFINITY),
            Op::False => (f64::NEG_INFINITY, f64::NEG_INFINITY),
            Op::Pred { lhs, rhs, flip, .. } => {
                if i < self.raw_base {
                    return ALL;
                }
                let row = &self.raw[i - self.raw_base];
                let cols: Vec<&[f64]> = row.iter().map(core::slice::from_ref).collect();
                let (l, r) = (lhs.eval(&cols, 0), rhs.eval(&cols, 0));
                let v = if *flip { r - l } else { l - r };
                (v, v)
            }
            Op::Not(c) => {
                let (lo, hi) = self.interval(*c, i);
                (-hi, -lo)
            }
            Op::And(x, y) | Op::Or(x, y) | Op::Implies(x, y) => {
                let (mut a, b) = (self.interval(*x, i), self.interval(*y, i));
                match &self.prog.ops[node] {
                    Op::And(..) => (a.0.min(b.0), a.1.min(b.1)),
                    Op::Or(..) => (a.0.max(b.0), a.1.max(b.1)),
                    _ => {
                        a = (-a.1, -a.0);
                        (a.0.max(b.0), a.1.max(b.1))
                    }
                }
            }
            Op::Always(a, _, _) | Op::Eventually(a, _, _) | Op::Until(a, _, _, _)
                if i.saturating_add(*a) >= self.samples =>
            {
                ALL
            }
            Op::Always(a, b, c) | Op::Eventually(a, b, c) => {
                let is_min = matches!(self.prog.ops[node], Op::Always(..));
                let init = if is_min { f64::INFINITY } else { f64::NEG_INFINITY };
                let (mut lo, mut hi) = (init, init);
                // One index past the known samples stands for the whole unknown tail.
                for j in i.saturating_add(*a)..=i.saturating_add(*b).min(self.samples) {
                    let (l, h) = self.interval(*c, j);
                    if is_min {
                        (lo, hi) = (lo.min(l), hi.min(h));
                    } else {
                        (lo, hi) = (lo.max(l), hi.max(h));
                    }
                }
                (lo, hi)
            }
            Op::Until(a, b, x, y) => {
                let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
                let (mut plo, mut phi) = (f64::INFINITY, f64::INFINITY);
                let mut next = i;
                for j in i.saturating_add(*a)..=i.saturating_add(*b).min(self.samples) {
                    while next < j {
                        let (l, h) = self.interval(*x, next);
                        (plo, phi) = (plo.min(l), phi.min(h));
                        next += 1;
                    }
                    let (l, h) = self.interval(*y, j);
                    (lo, hi) = (lo.max(l.min(plo)), hi.max(h.min(phi)));
                }
                (lo, hi)
            }
        }
    }

    /// Advances every node as far as its inputs allow; `None` flushes at the end of the stream.
    /// (Over 80 lines on purpose: one arm per operator, as the offline evaluator has.)
    fn step(&mut self, sample: Option<&[f64]>) {
        let end = sample.is_none();
        let n_total = self.samples; // valid when flushing
        for id in 0..self.nodes.len() {
            let op = self.prog.ops[id].clone();
            match op {
                Op::True | Op::False | Op::Pred { .. } => {
                    if let Some(row) = sample {
                        let v = match &op {
                            Op::True => f64::INFINITY,
                            Op::False => f64::NEG_INFINITY,
                            Op::Pred { lhs, rhs, flip, .. } => {
                                let cols: Vec<&[f64]> = row.iter().map(core::slice::from_ref).collect();
                                let (l, r) = (lhs.eval(&cols, 0), rhs.eval(&cols, 0));
                                if *flip { r - l } else { l - r }
                            }
                            _ => unreachable!("only leaves here"),
                        };
                        self.emit(id, v);
                    }
                }
                Op::Not(c) => {
                    while let Some(v) = self.nodes[c].out.pop_front() {
                        self.emit(id, -v);
                    }
                }
                Op::And(x, y) | Op::Or(x, y) | Op::Implies(x, y) => {
                    while !self.nodes[x].out.is_empty() && !self.nodes[y].out.is_empty() {
                        let a = self.nodes[x].out.pop_front().unwrap_or(f64::NAN);
                        let b = self.nodes[y].out.pop_front().unwrap_or(f64::NAN);
                        let v = match op {
                            Op::And(..) => a.min(b),
                            Op::Or(..) => a.max(b),
                            _ => (-a).max(b),
                        };
                        self.emit(id, v);
                    }
                }
                Op::Always(a, b, c) | Op::Eventually(a, b, c) => {
                    let incoming: Vec<f64> = self.nodes[c].out.drain(..).collect();
                    let mut ready = Vec::new();
                    let mut k = self.nodes[id].produced;
                    if let State::Window { dq, seen } = &mut self.nodes[id].state {
                        for v in incoming {
                            dq.push(*seen, v);
                            *seen += 1;
                            // Output k is final once child value k + b has arrived.
                            while k.checked_add(b).is_some_and(|need| *seen > need) {
                                dq.expire(k.saturating_add(a));
                                ready.push(dq.get());
                                k += 1;
                            }
                        }
                        if end {
                            while k < n_total {
                                dq.expire(k.saturating_add(a));
                                ready.push(dq.get());
                                k += 1;
                            }
                        }
                    }
                    for v in ready {
                        self.emit(id, v);
                    }
                }
                Op::Until(a, b, x, y) => {
                    let mut ready = Vec::new();
                    let pairs = self.nodes[x].out.len().min(self.nodes[y].out.len());
                    let incoming: Vec<(f64, f64)> = (0..pairs)
                        .map(|_| {
                            let phi = self.nodes[x].out.pop_front().unwrap_or(f64::NAN);
                            let psi = self.nodes[y].out.pop_front().unwrap_or(f64::NAN);
                            (phi, psi)
                        })
                        .collect();
                    let produced = self.nodes[id].produced;
                    if let State::Until { prefix, phi_hist, phi_fed, queue, q_lo, seen } =
                        &mut self.nodes[id].state
                    {
                        let mut k = produced;
                        let output = |k: usize,
                                      total: usize,
                                      prefix: &mut MonoDeque,
                                      phi_hist: &mut VecDeque<f64>,
                                      phi_fed: &mut usize,
                                      queue: &mut UntilQueue,
                                      q_lo: &mut usize|
                         -> f64 {
                            let m = match k.checked_add(a).filter(|&m| m < total) {
                                None => return f64::NEG_INFINITY,
                                Some(m) => m,
                            };
                            while *q_lo < m {
                                queue.pop();
                                *q_lo += 1;
                            }
                            let u = queue.get().f;
                            if a == 0 {
                                return u;
                            }
                            // Prefix min of φ over k..=k+a−1 (cut at the end).
                            let last = (m - 1).min(total - 1);
                            while *phi_fed <= last {
                                let v = phi_hist.pop_front().unwrap_or(f64::NAN);
                                prefix.push(*phi_fed, v);
                                *phi_fed += 1;
                            }
                            prefix.expire(k);
                            prefix.get().min(u)
                        };
                        for (phi, psi) in incoming {
                            queue.push(UntilAgg::leaf(psi, phi));
                            phi_hist.push_back(phi);
                            *seen += 1;
                            while k.checked_add(b).is_some_and(|need| *seen > need) {
                                ready.push(output(k, usize::MAX, prefix, phi_hist, phi_fed, queue, q_lo));
                                k += 1;
                            }
                        }
                        if end {
                            while k < n_total {
                                ready.push(output(k, n_total, prefix, phi_hist, phi_fed, queue, q_lo));
                                k += 1;
                            }
                        }
                    }
                    for v in ready {
                        self.emit(id, v);
                    }
                }
            }
        }
    }

    fn emit(&mut self, id: usize, v: f64) {
        self.nodes[id].produced += 1;
        if id == self.prog.root() {
            self.values.push(v);
        } else {
            self.nodes[id].out.push_back(v);
        }
    }
}
