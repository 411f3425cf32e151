//! The paper's control score: time share of the rule window spent near the target, upright.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, positive};
use crate::physics::dynamics::State;

/// Window and tolerances of the score (docs/control.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScoreConfig {
    /// First sample of the window (default 151).
    pub window_start: usize,
    /// Last sample of the window, inclusive (default 251).
    pub window_end: usize,
    /// Position tolerance |p − β| < this (m, default 0.2).
    pub position_tol: f64,
    /// Angle tolerance |θ| < this (rad, default 0.05).
    pub angle_tol: f64,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        ScoreConfig { window_start: 151, window_end: 251, position_tol: 0.2, angle_tol: 0.05 }
    }
}

impl ScoreConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        if self.window_start > self.window_end {
            return Err(Error::InvalidParam {
                field: "window_start",
                value: self.window_start as f64,
                reason: "must be <= window_end",
            });
        }
        positive("position_tol", self.position_tol)?;
        positive("angle_tol", self.angle_tol)?;
        Ok(())
    }

    /// Score of one episode in [0, 1]; samples of the window past the end count as failures.
    pub fn score(&self, states: &[State], beta: f64) -> f64 {
        let hits = (self.window_start..=self.window_end)
            .filter_map(|k| states.get(k))
            .filter(|x| self.hit(x, beta))
            .count();
        hits as f64 / self.window_len() as f64
    }

    /// Sample `k`'s share of the score when the state then is `x`: 1 / (window length) inside
    /// the window near the target, upright; else 0. Summed over an episode it is its score.
    pub fn share(&self, k: usize, x: &State, beta: f64) -> f64 {
        let inside = (self.window_start..=self.window_end).contains(&k);
        if inside && self.hit(x, beta) { 1.0 / self.window_len() as f64 } else { 0.0 }
    }

    fn hit(&self, x: &State, beta: f64) -> bool {
        (x[0] - beta).abs() < self.position_tol && x[2].abs() < self.angle_tol
    }

    fn window_len(&self) -> usize {
        self.window_end - self.window_start + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_window_samples_only() {
        let cfg = ScoreConfig::default();
        let mut states = vec![[5.0, 0.0, 0.0, 0.0]; 252];
        assert_eq!(cfg.score(&states, 0.0), 0.0);
        assert_eq!(cfg.score(&states, 5.0), 1.0);
        for x in states.iter_mut().take(151) {
            x[0] = 0.0;
        }
        assert_eq!(cfg.score(&states, 5.0), 1.0);
        states[200][2] = 0.05; // not strictly inside
        assert!((cfg.score(&states, 5.0) - 100.0 / 101.0).abs() < 1e-15);
        assert!((cfg.score(&states[..201], 5.0) - 49.0 / 101.0).abs() < 1e-15);
        assert!(ScoreConfig { window_start: 10, window_end: 5, ..cfg }.validate().is_err());
    }
}
