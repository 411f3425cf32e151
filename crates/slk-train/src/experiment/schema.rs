//! What a unit writes to `units/`: its result per system (prediction, samples, control,
//! physics, epochs, rules), read back by `--resume` and `slk-train report`.

use serde::{Deserialize, Serialize};

use crate::experiment::grid::{Method, Unit};
use slk_loop::{ControlSummary, ControllerKind, GoalFrame, LinearCheck};
use slk_model::train::EpochLog;

/// Uplink cost of the training data a method used for one system.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Samples {
    /// State packets sent.
    pub attempted: u64,
    /// State packets delivered.
    pub delivered: u64,
    /// Bits sent.
    pub bits: u64,
}

/// NRMSE of one method at the config's depths (percent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NrmseCell {
    /// The method.
    pub method: Method,
    /// One value per depth of the config; `None` where the rollout left the finite numbers.
    pub values: Vec<Option<f64>>,
}

/// One controller of one method on one system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlCell {
    /// The method whose model the controller uses.
    pub method: Method,
    /// The outcome.
    pub summary: ControlSummary,
}

/// What one unit measured on one system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemResult {
    /// System id (1–5 the paper's, 101 + i plant i of the config).
    pub system: u8,
    /// The rule target β (m).
    #[serde(default)]
    pub beta: f64,
    /// The system's rule as STL text.
    #[serde(default)]
    pub rule: String,
    /// NRMSE per method.
    pub nrmse: Vec<NrmseCell>,
    /// Training-data uplink cost per method (persistence needs none and is absent).
    pub samples: Vec<(Method, Samples)>,
    /// Closed-loop outcomes.
    pub control: Vec<ControlCell>,
    /// Mean robustness of the proposed model's mined latent rule on the test trajectories.
    pub latent_rule_robustness: Option<f64>,
    /// The latent rule as STL text, when one was mined.
    pub latent_rule: Option<String>,
    /// Epochs trained (best epoch + 1) per learned method.
    pub epochs: Vec<(Method, usize)>,
    /// Training and validation loss per epoch of every learned method's last phase.
    #[serde(default)]
    pub curves: Vec<(Method, LossCurve)>,
    /// Every learned model's latent spectrum and input direction against the plant's
    /// linearisation through its encoder, and its latent MPC's local closed loop.
    #[serde(default)]
    pub physics: Vec<(Method, LinearCheck)>,
    /// The proposed model's controllers (and the floor) with the rule's target moved at run
    /// time, when the config asks for this cell.
    #[serde(default)]
    pub moved_goals: Vec<MovedGoal>,
}

/// One controller's score with the goal moved by `delta` in one frame (config's own loop).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovedGoal {
    /// The move Δ of β (m).
    pub delta: f64,
    /// What the sensor encodes and the controllers aim at.
    pub frame: GoalFrame,
    /// The method whose model it is (the floor for `dmdc-mpc`).
    pub method: Method,
    /// The controller.
    pub controller: ControllerKind,
    /// Mean score over the episodes.
    pub score: f64,
    /// Mean score of the reference (the true LQR at the moved target, exact state).
    pub reference_score: f64,
}

/// A fit's loss per epoch (f32 is plenty for a curve and halves the unit files).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct LossCurve {
    /// Mean training loss per epoch.
    pub train: Vec<f32>,
    /// Validation loss per epoch.
    pub validation: Vec<f32>,
    /// Learning rate per epoch.
    pub lr: Vec<f32>,
}

impl LossCurve {
    /// The curve of a fit's history.
    pub fn of(history: &[EpochLog]) -> LossCurve {
        LossCurve {
            train: history.iter().map(|h| h.train_loss as f32).collect(),
            validation: history.iter().map(|h| h.val_loss as f32).collect(),
            lr: history.iter().map(|h| h.lr as f32).collect(),
        }
    }
}

/// Everything one unit measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnitResult {
    /// The unit.
    pub unit: Unit,
    /// One entry per system, in config order.
    pub systems: Vec<SystemResult>,
    /// Wall-clock seconds the unit took (not in the unit's file, which must be the same bits
    /// on every run: the run folder's `timings/` holds it).
    #[serde(skip)]
    pub seconds: f64,
    /// Seconds per stage (data, phase 1, shared, phase 2, individual, evaluation, control);
    /// in `timings/` like [`UnitResult::seconds`].
    #[serde(skip)]
    pub stage_seconds: Vec<(String, f64)>,
}

impl UnitResult {
    /// Checks that this result can have been computed with `cfg`: the unit is one of its grid,
    /// the systems are the config's in order, every NRMSE row has one value per depth (finite
    /// and ≥ 0, or absent where a rollout diverged), the floors are there, no more packets were
    /// delivered than sent, and every score is a fraction in [0, 1]. The error names the first
    /// field that fails (`systems[2].control[5].summary.score`) and its value. One validator
    /// for every reader of unit files: `--resume`, `slk-train report` and Python.
    pub fn check(&self, cfg: &crate::config::Config) -> Result<(), String> {
        if !crate::experiment::units(cfg).contains(&self.unit) {
            return Err(format!("unit {} is not one of the config's grid", self.unit.name()));
        }
        let ids: Vec<u8> = self.systems.iter().map(|s| s.system).collect();
        if ids != cfg.system_ids() {
            return Err(format!("systems {ids:?} are not the config's {:?}", cfg.system_ids()));
        }
        let fraction = |field: String, v: f64| {
            if (0.0..=1.0).contains(&v) { Ok(()) } else { Err(format!("{field} = {v}: must be in [0, 1]")) }
        };
        for (si, s) in self.systems.iter().enumerate() {
            let at = |rest: String| format!("systems[{si}].{rest}");
            for m in [Method::Persistence, Method::Dmdc] {
                if !s.nrmse.iter().any(|n| n.method == m) {
                    return Err(at(format!("nrmse: the {} floor is missing", m.name())));
                }
            }
            for (ni, n) in s.nrmse.iter().enumerate() {
                if n.values.len() != cfg.depths.len() {
                    return Err(at(format!(
                        "nrmse[{ni}] ({}): {} values for the config's {} depths",
                        n.method.name(),
                        n.values.len(),
                        cfg.depths.len()
                    )));
                }
                if let Some(v) = n.values.iter().flatten().find(|v| !(v.is_finite() && **v >= 0.0)) {
                    return Err(at(format!(
                        "nrmse[{ni}] ({}) = {v}: must be finite and >= 0",
                        n.method.name()
                    )));
                }
            }
            for (xi, (m, x)) in s.samples.iter().enumerate() {
                if x.bits < x.attempted {
                    return Err(at(format!(
                        "samples[{xi}] ({}): {} bits for {} packets sent (each carries at least one)",
                        m.name(),
                        x.bits,
                        x.attempted
                    )));
                }
                if x.delivered > x.attempted {
                    return Err(at(format!(
                        "samples[{xi}] ({}): {} packets delivered of {} sent",
                        m.name(),
                        x.delivered,
                        x.attempted
                    )));
                }
            }
            let loops: Vec<(usize, bool, bool)> = crate::experiment::unit::control_variants(&cfg.control)
                .iter()
                .map(|v| (v.packet_inputs, v.ack, v.tracking))
                .collect();
            for &(m, ack, tracking) in &loops {
                let floor = |c: &&ControlCell| {
                    c.method == Method::Dmdc
                        && (c.summary.packet_inputs, c.summary.ack, c.summary.tracking) == (m, ack, tracking)
                };
                if !s.control.iter().any(|c| floor(&c)) {
                    return Err(at(format!(
                        "control: the DMDc floor of the loop M = {m}, ack {ack}, tracking {tracking} is missing"
                    )));
                }
            }
            for (ci, c) in s.control.iter().enumerate() {
                let f = |name: &str| at(format!("control[{ci}].summary.{name}"));
                let key = (c.summary.packet_inputs, c.summary.ack, c.summary.tracking);
                if !loops.contains(&key) {
                    return Err(format!(
                        "{}: M = {}, ack {}, tracking {} is not one of the config's loops {loops:?} (M, ack, tracking)",
                        at(format!("control[{ci}].summary")),
                        key.0,
                        key.1,
                        key.2
                    ));
                }
                let same = |d: &ControlCell| {
                    d.method == c.method
                        && d.summary.controller == c.summary.controller
                        && (d.summary.packet_inputs, d.summary.ack, d.summary.tracking) == key
                };
                if s.control[..ci].iter().any(same) {
                    return Err(format!(
                        "{}: a second {} {} of the loop M = {}",
                        at(format!("control[{ci}]")),
                        c.method.name(),
                        c.summary.controller.name(),
                        key.0
                    ));
                }
                fraction(f("score"), c.summary.score)?;
                fraction(f("reference_score"), c.summary.reference_score)?;
                let links = [
                    ("uplink_delivered", c.summary.uplink_delivered, c.summary.uplink_packets),
                    ("downlink_delivered", c.summary.downlink_delivered, c.summary.downlink_packets),
                ];
                if let Some((name, got, sent)) = links.into_iter().find(|l| l.1 > l.2) {
                    return Err(format!("{}: {got} delivered of {sent} sent", f(name)));
                }
                let bits = [
                    ("uplink_bits", c.summary.uplink_bits, c.summary.uplink_packets),
                    ("downlink_bits", c.summary.downlink_bits, c.summary.downlink_packets),
                ];
                if let Some((name, bits, sent)) = bits.into_iter().find(|b| b.1 < b.2) {
                    return Err(format!(
                        "{} = {bits} for {sent} packets sent: each carries at least one bit",
                        f(name)
                    ));
                }
                if c.summary.packet_inputs == 0 {
                    return Err(format!("{} = 0: must be >= 1", f("packet_inputs")));
                }
            }
            for (gi, g) in s.moved_goals.iter().enumerate() {
                fraction(at(format!("moved_goals[{gi}].score")), g.score)?;
                fraction(at(format!("moved_goals[{gi}].reference_score")), g.reference_score)?;
            }
        }
        Ok(())
    }
}
