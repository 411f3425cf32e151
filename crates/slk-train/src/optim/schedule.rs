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
}

impl Schedule {
    /// The converged preset's schedule: halve after 5 flat epochs, down to 1e-5.
    pub const PLATEAU: Schedule = Schedule::Plateau { factor: 0.5, patience: 5, min_lr: 1e-5 };

    /// Checks the fields; `field` names the schedule in errors.
    pub fn validate(&self, field: &'static str) -> Result<()> {
        if let Schedule::Plateau { factor, patience, min_lr } = *self {
            let bad = |reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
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
    best: f64,
    since_best: usize,
    since_cut: usize,
}

impl Plateau {
    /// Starts at `lr`; stops after `patience` epochs whose validation loss is not below
    /// `best × (1 − min_delta)`.
    pub fn new(schedule: Schedule, lr: f64, patience: usize, min_delta: f64) -> Self {
        Plateau { schedule, patience, min_delta, lr, best: f64::INFINITY, since_best: 0, since_cut: 0 }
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

    /// Takes an epoch's validation loss.
    pub fn observe(&mut self, val_loss: f64) -> Decision {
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
        let mut p = Plateau::new(Schedule::Constant, 1e-3, 3, 0.0);
        assert_eq!(p.observe(1.0), Decision::Improved);
        assert_eq!(p.observe(0.5), Decision::Improved);
        assert_eq!(p.observe(0.6), Decision::Continue(1e-3));
        assert_eq!(p.observe(0.5), Decision::Continue(1e-3));
        assert_eq!(p.observe(0.7), Decision::Stop);
    }

    #[test]
    fn plateau_cuts_the_rate_and_respects_the_floor_and_min_delta() {
        let s = Schedule::Plateau { factor: 0.5, patience: 2, min_lr: 0.3 };
        let mut p = Plateau::new(s, 1.0, 10, 0.01);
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
}
