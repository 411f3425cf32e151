//! A scenario: one system with its rule, its data controller and the data recipe (docs/plant.md).

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::dataset::Trajectory;
use crate::error::{Error, Result, finite, non_negative};
use crate::lqr::{Lqr, LqrConfig};
use crate::physics::dynamics::State;
use crate::physics::plant::{CartPole, SimConfig};
use crate::score::ScoreConfig;
use crate::system::System;

/// Box of uniform initial states `[lo, hi]` per component `[p, v, θ, ω]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialStateBox {
    /// Lower corner.
    pub lo: State,
    /// Upper corner.
    pub hi: State,
}

impl Default for InitialStateBox {
    /// p ~ U(−1, 1), v, θ, ω ~ U(−0.1, 0.1) (docs/plant.md).
    fn default() -> Self {
        InitialStateBox { lo: [-1.0, -0.1, -0.1, -0.1], hi: [1.0, 0.1, 0.1, 0.1] }
    }
}

impl InitialStateBox {
    /// Checks the corners are finite and ordered.
    pub fn validate(&self) -> Result<()> {
        const LO: [&str; 4] = ["initial.lo[0]", "initial.lo[1]", "initial.lo[2]", "initial.lo[3]"];
        const HI: [&str; 4] = ["initial.hi[0]", "initial.hi[1]", "initial.hi[2]", "initial.hi[3]"];
        for i in 0..4 {
            finite(LO[i], self.lo[i])?;
            finite(HI[i], self.hi[i])?;
            if self.lo[i] > self.hi[i] {
                return Err(Error::InvalidParam { field: LO[i], value: self.lo[i], reason: "must be <= hi" });
            }
        }
        Ok(())
    }

    /// Draws one initial state.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> State {
        core::array::from_fn(|i| self.lo[i] + (self.hi[i] - self.lo[i]) * rng.random::<f64>())
    }
}

/// One system with everything needed to generate its rule-following data and score it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The plant and its rule target β.
    pub system: System,
    /// Sampling, noise and saturation.
    #[serde(default)]
    pub sim: SimConfig,
    /// Weights of the rule-following LQR.
    #[serde(default)]
    pub lqr: LqrConfig,
    /// Exploration noise σ_w as a fraction of u_max (default 0.05).
    #[serde(default = "default_exploration")]
    pub exploration_std_frac: f64,
    /// Rule tolerance ε around β (m, default 0.2; 0 gives the paper's literal rule).
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
    /// Transitions per episode (default 251, so 252 states).
    #[serde(default = "default_steps")]
    pub steps: usize,
    /// Initial-state distribution.
    #[serde(default)]
    pub initial: InitialStateBox,
    /// The score's window and tolerances.
    #[serde(default)]
    pub score: ScoreConfig,
}

fn default_exploration() -> f64 {
    0.05
}
fn default_epsilon() -> f64 {
    0.2
}
fn default_steps() -> usize {
    251
}

impl Scenario {
    /// The scenario of a system with every default of docs/plant.md.
    pub fn new(system: System) -> Self {
        Scenario {
            system,
            sim: SimConfig::default(),
            lqr: LqrConfig::default(),
            exploration_std_frac: default_exploration(),
            epsilon: default_epsilon(),
            steps: default_steps(),
            initial: InitialStateBox::default(),
            score: ScoreConfig::default(),
        }
    }

    /// Paper system `id` (1..=5) with every default.
    pub fn paper(id: u8) -> Result<Self> {
        Ok(Self::new(System::paper(id)?))
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        finite("system.beta", self.system.beta)?;
        self.sim.validate()?;
        self.lqr.validate()?;
        non_negative("exploration_std_frac", self.exploration_std_frac)?;
        non_negative("epsilon", self.epsilon)?;
        if self.steps == 0 {
            return Err(Error::InvalidParam { field: "steps", value: 0.0, reason: "must be >= 1" });
        }
        self.initial.validate()?;
        self.score.validate()
    }

    /// The upright set-point `[β, 0, 0, 0]`.
    pub fn setpoint(&self) -> State {
        [self.system.beta, 0.0, 0.0, 0.0]
    }

    /// The system's rule φ_i as STL text (docs/plant.md), over the score window.
    pub fn rule_text(&self) -> String {
        let b = self.system.beta;
        format!(
            "always[{},{}]((p >= {}) && (p <= {}))",
            self.score.window_start,
            self.score.window_end,
            b - self.epsilon,
            b + self.epsilon
        )
    }

    /// Builds the plant and its LQR once, ready to run episodes.
    pub fn rule_follower(&self) -> Result<RuleFollower> {
        self.validate()?;
        let plant = CartPole::new(self.system.params, self.sim)?;
        let lqr = Lqr::for_plant(&plant, self.system.beta, &self.lqr)?;
        let exploration_std = self.exploration_std_frac * plant.u_max();
        Ok(RuleFollower { plant, lqr, exploration_std, steps: self.steps })
    }
}

/// A plant under its rule-following LQR: generates the data the models learn from.
#[derive(Debug, Clone)]
pub struct RuleFollower {
    /// The true plant.
    pub plant: CartPole,
    /// Its LQR at the rule target.
    pub lqr: Lqr,
    /// σ_w of the exploration noise (N).
    pub exploration_std: f64,
    /// Transitions per episode.
    pub steps: usize,
}

impl RuleFollower {
    /// Runs one episode from `x0`; `explore` adds the exploration noise. The recorded input is
    /// the saturated force actually applied.
    pub fn episode<R: Rng + ?Sized>(&self, x0: State, explore: bool, rng: &mut R) -> Result<Trajectory> {
        let mut states = Vec::with_capacity(self.steps + 1);
        let mut inputs = Vec::with_capacity(self.steps);
        let mut x = x0;
        states.push(x);
        for k in 0..self.steps {
            let mut u = self.lqr.control(&x);
            if explore && self.exploration_std > 0.0 {
                let w: f64 = rng.sample(StandardNormal);
                u += self.exploration_std * w;
            }
            let u = self.plant.saturate(u);
            x = self.plant.step_noisy(&x, u, rng);
            if !x.iter().all(|v| v.is_finite()) || !u.is_finite() {
                return Err(Error::Diverged { step: k + 1 });
            }
            inputs.push(u);
            states.push(x);
        }
        Ok(Trajectory { states, inputs })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream_rng;

    #[test]
    fn rule_text_and_validation() {
        let s = Scenario::paper(2).unwrap();
        assert_eq!(s.rule_text(), "always[151,251]((p >= 1.8) && (p <= 2.2))");
        let mut bad = s;
        bad.initial.lo[2] = 1.0;
        assert!(matches!(bad.validate(), Err(Error::InvalidParam { field: "initial.lo[2]", .. })));
        let mut bad = s;
        bad.exploration_std_frac = -0.1;
        assert!(matches!(
            bad.rule_follower(),
            Err(Error::InvalidParam { field: "exploration_std_frac", .. })
        ));
    }

    #[test]
    fn episode_shape_and_saturation() {
        let s = Scenario::paper(5).unwrap();
        let rf = s.rule_follower().unwrap();
        let mut rng = stream_rng(0, 0);
        let tr = rf.episode([-1.0, 0.0, 0.0, 0.0], true, &mut rng).unwrap();
        assert_eq!(tr.states.len(), 252);
        assert_eq!(tr.inputs.len(), 251);
        assert!(tr.inputs.iter().all(|u| u.abs() <= rf.plant.u_max()));
    }

    #[test]
    fn json_defaults_fill_in() {
        let s: Scenario = serde_json::from_str(
            r#"{"system": {"id": 1, "params": {"pole_mass": 1, "cart_mass": 5, "length": 0.2}, "beta": 0}}"#,
        )
        .unwrap();
        assert_eq!(s, Scenario::paper(1).unwrap());
        let e = serde_json::from_str::<Scenario>(r#"{"system": {"id": 1}, "bogus": 1}"#);
        assert!(e.is_err());
    }
}
