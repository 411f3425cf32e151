//! Adam (Kingma & Ba) with the L2 penalty λ‖W‖² of docs/method.md added to the gradient as 2λW.

use serde::{Deserialize, Serialize};

use crate::ParamStore;

/// Adam settings; defaults are docs/method.md's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    /// Learning rate (default 2e-3).
    pub lr: f64,
    /// First-moment decay β1 (default 0.9).
    pub beta1: f64,
    /// Second-moment decay β2 (default 0.999).
    pub beta2: f64,
    /// Denominator guard ε (default 1e-8).
    pub eps: f64,
    /// λ of the loss term λ‖W‖² on weight matrices (default 1e-6).
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig { lr: 2e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 1e-6 }
    }
}

/// The optimiser's step counter; moments live in the parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    cfg: AdamConfig,
    t: i32,
}

impl Adam {
    /// A fresh optimiser.
    pub fn new(cfg: AdamConfig) -> Self {
        Adam { cfg, t: 0 }
    }

    /// The current learning rate.
    pub fn lr(&self) -> f64 {
        self.cfg.lr
    }

    /// Sets the learning rate of the next steps (a schedule's decision); moments are kept.
    pub fn set_lr(&mut self, lr: f64) {
        self.cfg.lr = lr;
    }

    /// Steps taken.
    pub fn steps(&self) -> i32 {
        self.t
    }

    /// One update of every trainable parameter from its gradient.
    pub fn step(&mut self, store: &mut ParamStore) {
        self.t += 1;
        let c = self.cfg;
        let (b1, b2) = (c.beta1 as f32, c.beta2 as f32);
        let bc1 = 1.0 - c.beta1.powi(self.t);
        let bc2 = 1.0 - c.beta2.powi(self.t);
        let step = (c.lr * bc2.sqrt() / bc1) as f32;
        let eps = (c.eps * bc2.sqrt()) as f32;
        let wd = (2.0 * c.weight_decay) as f32;
        for p in store.params.iter_mut().filter(|p| p.trainable) {
            let k = Step { b1, b2, step, eps, decay: if p.decay { wd } else { 0.0 } };
            update(&k, &mut p.value, &p.grad, &mut p.m, &mut p.v);
        }
    }
}

/// The scalars of one Adam update.
struct Step {
    b1: f32,
    b2: f32,
    step: f32,
    eps: f32,
    decay: f32,
}

/// One parameter's update, element by element; the AVX2 build where the core has it (the same
/// operations in the same order, element-wise, so the same bits: only the lanes are wider).
fn update(k: &Step, value: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the core has AVX2 (asked just above), the one requirement of calling a
        // function compiled with `target_feature(enable = "avx2")`.
        return unsafe { update_avx2(k, value, grad, m, v) };
    }
    update_body(k, value, grad, m, v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn update_avx2(k: &Step, value: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) {
    update_body(k, value, grad, m, v)
}

/// The update over zipped slices (no index checks, so it vectorises).
#[inline(always)]
fn update_body(k: &Step, value: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) {
    for (((w, &g), m), v) in value.iter_mut().zip(grad).zip(m.iter_mut()).zip(v.iter_mut()) {
        let g = tiny_to_zero(g + k.decay * *w);
        *m = flush(k.b1 * *m + (1.0 - k.b1) * g);
        *v = flush(k.b2 * *v + (1.0 - k.b2) * g * g);
        *w -= k.step * *m / (v.sqrt() + k.eps);
    }
}

/// Moments of parameters whose gradient is (nearly) always zero, e.g. of a dead ReLU unit,
/// decay into subnormal floats, which x86 cores compute with a large penalty: flush them to 0.
#[inline]
fn flush(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

/// Gradients below 1e-19 square to subnormals: treat them as zero.
#[inline]
fn tiny_to_zero(g: f32) -> f32 {
    if g.abs() < 1e-19 { 0.0 } else { g }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 build of the update gives the plain build's bits (tiny, flushed and ordinary
    /// values, a length that leaves a remainder of every lane width).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_update_equals_the_plain_update_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this core: only the plain build runs here");
            return;
        }
        let n = 37;
        let wave = |k: usize, s: f32| (0..n).map(|i| s * ((i * k) as f32 * 0.37).sin()).collect::<Vec<f32>>();
        let mut grad = wave(3, 1e-2);
        grad[4] = 1e-20; // below the tiny-gradient cut
        let (mut m, v) = (wave(5, 1e-3), wave(7, 1e-6).iter().map(|x| x.abs()).collect::<Vec<_>>());
        (m[6], grad[6]) = (1e-39, 0.0); // a moment decaying into the subnormals
        let k = Step { b1: 0.9, b2: 0.999, step: 2e-3, eps: 1e-8, decay: 2e-6 };
        let mut w = wave(2, 1.0);
        w[6] = 0.0; // no decay term either: the moment only decays
        let (mut w1, mut m1, mut v1) = (w.clone(), m.clone(), v.clone());
        update_body(&k, &mut w1, &grad, &mut m1, &mut v1);
        let (mut w2, mut m2, mut v2) = (w, m, v);
        // SAFETY: the core has AVX2 (checked above).
        unsafe { update_avx2(&k, &mut w2, &grad, &mut m2, &mut v2) };
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&w1), bits(&w2));
        assert_eq!(bits(&m1), bits(&m2));
        assert_eq!(bits(&v1), bits(&v2));
        assert_eq!(m1[6], 0.0, "the subnormal moment is flushed");
    }

    #[test]
    fn minimises_a_quadratic() {
        let mut s = ParamStore::default();
        let id = s.add("w", 1, 2, vec![3.0, -2.0], false);
        let mut adam = Adam::new(AdamConfig { lr: 0.05, ..Default::default() });
        for _ in 0..2000 {
            // loss = (w0 − 1)² + (w1 + 0.5)²
            let w = s.get(id).value.clone();
            s.get_mut(id).grad = vec![2.0 * (w[0] - 1.0), 2.0 * (w[1] + 0.5)];
            adam.step(&mut s);
        }
        let w = &s.get(id).value;
        assert!((w[0] - 1.0).abs() < 1e-3 && (w[1] + 0.5).abs() < 1e-3, "{w:?}");
        assert_eq!(adam.steps(), 2000);
    }
}
