//! Seeded rule-following data sets with a trajectory-level train/validation/test split.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::physics::dynamics::State;
use crate::rng::{stream_rng, trajectory_stream};
use crate::scenario::Scenario;

/// One episode: `states.len() == inputs.len() + 1`, `inputs[k]` drives `states[k] → states[k+1]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    /// States x_0..x_T.
    pub states: Vec<State>,
    /// Applied (saturated) inputs u_0..u_{T−1}.
    pub inputs: Vec<f64>,
}

impl Trajectory {
    /// Number of transitions.
    pub fn transitions(&self) -> usize {
        self.inputs.len()
    }

    /// Checks shape and finiteness; `index` names the trajectory in errors.
    pub fn validate(&self, index: usize) -> Result<()> {
        if self.states.len() != self.inputs.len() + 1 {
            return Err(Error::TrajectoryShape {
                index,
                states: self.states.len(),
                inputs: self.inputs.len(),
            });
        }
        if let Some(sample) = self.states.iter().position(|x| !x.iter().all(|v| v.is_finite())) {
            return Err(Error::NonFinite { index, sample });
        }
        if let Some(sample) = self.inputs.iter().position(|u| !u.is_finite()) {
            return Err(Error::NonFinite { index, sample });
        }
        Ok(())
    }
}

/// How many trajectories and how they are split (docs/plant.md defaults: 100, 70 / 15 / 15).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// Number of trajectories (default 100).
    pub trajectories: usize,
    /// Share of trajectories for training (default 0.70).
    pub train_frac: f64,
    /// Share for validation (default 0.15); the rest is the test split.
    pub validation_frac: f64,
    /// Add exploration noise to the LQR input (default true).
    pub explore: bool,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig { trajectories: 100, train_frac: 0.70, validation_frac: 0.15, explore: true }
    }
}

impl DatasetConfig {
    /// Split sizes `(train, validation, test)`, rounded to the nearest trajectory.
    pub fn split_sizes(&self) -> Result<(usize, usize, usize)> {
        let bad = |field, value, reason| Err(Error::InvalidParam { field, value, reason });
        let (t, v) = (self.train_frac, self.validation_frac);
        if !(t.is_finite() && t > 0.0 && t <= 1.0) {
            return bad("train_frac", t, "must be in (0, 1]");
        }
        if !(v.is_finite() && v >= 0.0 && t + v <= 1.0) {
            return bad("validation_frac", v, "must be >= 0 with train_frac + validation_frac <= 1");
        }
        if self.trajectories == 0 {
            return bad("trajectories", 0.0, "must be >= 1");
        }
        let n = self.trajectories as f64;
        let train = ((t * n).round() as usize).clamp(1, self.trajectories);
        let val = ((v * n).round() as usize).min(self.trajectories - train);
        Ok((train, val, self.trajectories - train - val))
    }
}

/// A system's rule-following data, split by trajectory; the same seed gives the same bits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dataset {
    /// How the data was made.
    pub scenario: Scenario,
    /// The seed it was made with.
    pub seed: u64,
    /// Training trajectories.
    pub train: Vec<Trajectory>,
    /// Validation trajectories.
    pub validation: Vec<Trajectory>,
    /// Test trajectories.
    pub test: Vec<Trajectory>,
}

impl Dataset {
    /// Generates the data of `scenario`; trajectory j draws from its own stream of `seed`.
    pub fn generate(scenario: &Scenario, cfg: &DatasetConfig, seed: u64) -> Result<Dataset> {
        let (n_train, n_val, _) = cfg.split_sizes()?;
        let rf = scenario.rule_follower()?;
        let mut all = (0..cfg.trajectories).map(|j| {
            let mut rng = stream_rng(seed, trajectory_stream(scenario.system.id, j));
            let x0 = scenario.initial.sample(&mut rng);
            rf.episode(x0, cfg.explore, &mut rng)
        });
        let train = all.by_ref().take(n_train).collect::<Result<Vec<_>>>()?;
        let validation = all.by_ref().take(n_val).collect::<Result<Vec<_>>>()?;
        let test = all.collect::<Result<Vec<_>>>()?;
        Ok(Dataset { scenario: *scenario, seed, train, validation, test })
    }

    /// All trajectories in order: train, validation, test.
    pub fn all(&self) -> impl Iterator<Item = &Trajectory> {
        self.train.iter().chain(&self.validation).chain(&self.test)
    }

    /// Checks every trajectory's shape and values and the scenario.
    pub fn validate(&self) -> Result<()> {
        self.scenario.validate()?;
        self.all().enumerate().try_for_each(|(i, t)| t.validate(i))
    }

    /// Parses and validates a data set from JSON.
    pub fn from_json(text: &str) -> Result<Dataset> {
        let d: Dataset = serde_json::from_str(text)?;
        d.validate()?;
        Ok(d)
    }

    /// The data set as JSON (f64 values round-trip exactly).
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string(self)?)
    }

    /// Writes the data set as JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, self.to_json()?.as_bytes())
    }

    /// Reads and validates a data set written by [`Dataset::save`].
    pub fn load(path: &Path) -> Result<Dataset> {
        let bytes = crate::io::read(path)?;
        let text = String::from_utf8(bytes).map_err(|e| Error::Io {
            path: path.display().to_string(),
            message: format!("not UTF-8: {e}"),
        })?;
        Self::from_json(&text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_sizes_round_and_reject_bad_fractions() {
        let d = DatasetConfig::default();
        assert_eq!(d.split_sizes().unwrap(), (70, 15, 15));
        assert_eq!(DatasetConfig { trajectories: 10, ..d }.split_sizes().unwrap(), (7, 2, 1));
        assert_eq!(DatasetConfig { trajectories: 1, ..d }.split_sizes().unwrap(), (1, 0, 0));
        let e = DatasetConfig { train_frac: 1.2, ..d }.split_sizes().unwrap_err();
        assert!(matches!(e, Error::InvalidParam { field: "train_frac", .. }));
        let e = DatasetConfig { validation_frac: 0.5, ..d }.split_sizes().unwrap_err();
        assert!(matches!(e, Error::InvalidParam { field: "validation_frac", .. }));
        assert!(DatasetConfig { trajectories: 0, ..d }.split_sizes().is_err());
    }

    #[test]
    fn json_round_trip_is_exact_and_bad_data_is_rejected() {
        let s = Scenario::paper(3).unwrap();
        let cfg = DatasetConfig { trajectories: 10, ..Default::default() };
        let d = Dataset::generate(&s, &cfg, 11).unwrap();
        let text = d.to_json().unwrap();
        assert_eq!(Dataset::from_json(&text).unwrap(), d);
        let mut bad = d.clone();
        bad.test[0].inputs.pop();
        let e = Dataset::from_json(&bad.to_json().unwrap()).unwrap_err();
        assert!(matches!(e, Error::TrajectoryShape { index: 9, .. }), "{e}");
        // NaN is written by serde_json as null, which is refused on read.
        let mut bad = d.clone();
        bad.train[1].states[7][2] = f64::NAN;
        assert!(Dataset::from_json(&bad.to_json().unwrap()).is_err());
    }
}
