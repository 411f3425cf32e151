//! Adam (Kingma & Ba) with the L2 penalty λ‖W‖² of docs/method.md added to the gradient as 2λW.

use serde::{Deserialize, Serialize};

use crate::model::ParamStore;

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
            let decay = if p.decay { wd } else { 0.0 };
            for i in 0..p.value.len() {
                let g = tiny_to_zero(p.grad[i] + decay * p.value[i]);
                p.m[i] = flush(b1 * p.m[i] + (1.0 - b1) * g);
                p.v[i] = flush(b2 * p.v[i] + (1.0 - b2) * g * g);
                p.value[i] -= step * p.m[i] / (p.v[i].sqrt() + eps);
            }
        }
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
