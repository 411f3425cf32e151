//! Learning-rate schedules and the early-stopping rule of a fit, decided per epoch from the
//! validation loss.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How the learning rate moves over a fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Schedule {
    /// The optimiser's learning rate throughout (the paper's).
    Constant,
    /// Multiply the learning rate by `factor` after `patience` epochs without a better
    /// validation loss, never below `min_lr`.
    Plateau {
        /// Factor in (0, 1).
        factor: f64,
        /// Epochs without improvement before a cut.
        patience: usize,
        /// Lowest learning rate.
        min_lr: f64,
    },
    /// Anneal from the optimiser's learning rate to `min_lr` along half a cosine over the
    /// fit's epoch cap (SGDR without restarts, Loshchilov and Hutter).
    Cosine {
        /// Learning rate of the last epoch.
        min_lr: f64,
    },
}

impl Schedule {
    /// The converged preset's schedule: a cosine down to 1e-5.
    pub const COSINE: Schedule = Schedule::Cosine { min_lr: 1e-5 };
    /// The plateau preset's schedule: halve after 5 flat epochs, down to 1e-5.
    pub const PLATEAU: Schedule = Schedule::Plateau { factor: 0.5, patience: 5, min_lr: 1e-5 };

    /// Checks the fields; `field` names the schedule in errors.
    pub fn validate(&self, field: &'static str) -> Result<()> {
        let bad = |reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
        if let Schedule::Cosine { min_lr } = *self
            && !(min_lr.is_finite() && min_lr >= 0.0)
        {
            return bad("cosine min_lr must be finite and >= 0");
        }
        if let Schedule::Plateau { factor, patience, min_lr } = *self {
            if !(factor > 0.0 && factor < 1.0) {
                return bad("plateau factor must be in (0, 1)");
            }
            if patience == 0 {
                return bad("plateau patience must be >= 1");
            }
            if !(min_lr.is_finite() && min_lr > 0.0) {
                return bad("plateau min_lr must be finite and > 0");
            }
        }
        Ok(())
    }
}

/// What the schedule decides after an epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// The validation loss improved: keep these weights.
    Improved,
    /// Go on at this learning rate.
    Continue(f64),
    /// Stop: `patience` epochs without improvement.
    Stop,
}

/// Early stopping and the learning-rate schedule of one fit.
#[derive(Debug, Clone)]
pub struct Plateau {
    schedule: Schedule,
    patience: usize,
    min_delta: f64,
    lr: f64,
    lr0: f64,
    horizon: usize,
    epochs: usize,
    best: f64,
    since_best: usize,
    since_cut: usize,
}

impl Plateau {
    /// Starts at `lr`; stops after `patience` epochs whose validation loss is not below
    /// `best × (1 − min_delta)`; a cosine schedule anneals over `horizon` epochs.
    pub fn new(schedule: Schedule, lr: f64, patience: usize, min_delta: f64, horizon: usize) -> Self {
        Plateau {
            schedule,
            patience,
            min_delta,
            lr,
            lr0: lr,
            horizon,
            epochs: 0,
            best: f64::INFINITY,
            since_best: 0,
            since_cut: 0,
        }
    }

    /// Forgets the best loss (the loss itself changed, e.g. a rule was mined).
    pub fn reset_best(&mut self) {
        self.best = f64::INFINITY;
        self.since_best = 0;
        self.since_cut = 0;
    }

    /// The learning rate now.
    pub fn lr(&self) -> f64 {
        self.lr
    }

    /// Takes an epoch's validation loss; the learning rate of the next epoch is then
    /// [`Plateau::lr`].
    pub fn observe(&mut self, val_loss: f64) -> Decision {
        self.epochs += 1;
        if let Schedule::Cosine { min_lr } = self.schedule {
            let t = (self.epochs as f64 / self.horizon.max(1) as f64).min(1.0);
            self.lr = min_lr + 0.5 * (self.lr0 - min_lr) * (1.0 + (core::f64::consts::PI * t).cos());
        }
        if val_loss < self.best * (1.0 - self.min_delta) || self.best == f64::INFINITY {
            self.best = val_loss;
            self.since_best = 0;
            self.since_cut = 0;
            return Decision::Improved;
        }
        self.since_best += 1;
        self.since_cut += 1;
        if self.since_best >= self.patience {
            return Decision::Stop;
        }
        if let Schedule::Plateau { factor, patience, min_lr } = self.schedule
            && self.since_cut >= patience
            && self.lr > min_lr
        {
            self.lr = (self.lr * factor).max(min_lr);
            self.since_cut = 0;
        }
        Decision::Continue(self.lr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_stops_after_patience_flat_epochs() {
        let mut p = Plateau::new(Schedule::Constant, 1e-3, 3, 0.0, 100);
        assert_eq!(p.observe(1.0), Decision::Improved);
        assert_eq!(p.observe(0.5), Decision::Improved);
        assert_eq!(p.observe(0.6), Decision::Continue(1e-3));
        assert_eq!(p.observe(0.5), Decision::Continue(1e-3));
        assert_eq!(p.observe(0.7), Decision::Stop);
    }

    #[test]
    fn plateau_cuts_the_rate_and_respects_the_floor_and_min_delta() {
        let s = Schedule::Plateau { factor: 0.5, patience: 2, min_lr: 0.3 };
        let mut p = Plateau::new(s, 1.0, 10, 0.01, 100);
        assert_eq!(p.observe(1.0), Decision::Improved);
        // 0.995 is not 1 % better: it counts as flat.
        assert_eq!(p.observe(0.995), Decision::Continue(1.0));
        assert_eq!(p.observe(1.0), Decision::Continue(0.5));
        assert_eq!(p.observe(1.0), Decision::Continue(0.5));
        assert_eq!(p.observe(1.0), Decision::Continue(0.3));
        assert_eq!(p.observe(0.5), Decision::Improved);
        assert_eq!(p.lr(), 0.3);
        assert!(Schedule::Plateau { factor: 1.0, patience: 1, min_lr: 1e-6 }.validate("s").is_err());
        assert!(Schedule::PLATEAU.validate("s").is_ok());
    }

    #[test]
    fn cosine_anneals_from_the_rate_to_its_floor_over_the_horizon() {
        let mut p = Plateau::new(Schedule::Cosine { min_lr: 1e-4 }, 1e-2, 1000, 0.0, 10);
        let mut lrs = vec![p.lr()];
        // A loss that improves every epoch: the rate moves all the same.
        for e in 0..12 {
            assert_eq!(p.observe(1.0 / (e + 1) as f64), Decision::Improved);
            lrs.push(p.lr());
        }
        assert_eq!(lrs[0], 1e-2);
        assert!((lrs[5] - 0.5 * (1e-2 + 1e-4)).abs() < 1e-15, "half-way: {}", lrs[5]);
        assert!(lrs.windows(2).take(10).all(|w| w[1] < w[0]), "{lrs:?}");
        assert!((lrs[10] - 1e-4).abs() < 1e-15 && lrs[11] == lrs[10] && lrs[12] == lrs[10], "{lrs:?}");
        // Flat epochs still stop it after the patience.
        let mut q = Plateau::new(Schedule::Cosine { min_lr: 0.0 }, 1.0, 2, 0.0, 100);
        assert_eq!(q.observe(1.0), Decision::Improved);
        assert!(matches!(q.observe(1.0), Decision::Continue(lr) if lr < 1.0));
        assert_eq!(q.observe(1.0), Decision::Stop);
        assert!(Schedule::Cosine { min_lr: -1e-5 }.validate("s").is_err());
        assert!(Schedule::Cosine { min_lr: f64::NAN }.validate("s").is_err());
        assert!(Schedule::Cosine { min_lr: 0.0 }.validate("s").is_ok());
    }
}
