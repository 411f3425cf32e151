//! Closed-loop control over the link: the true plant, the sensor's encoder, uplink loss
//! bridged by the model's prediction, one of the controllers, packetised predictive control
//! on the downlink (each packet carries the next M planned inputs; the actuator plays from its
//! buffer through losses), the score, and the bits spent in each direction.
//!
//! With tracking (`eval/tracking.rs`) each packet leads with the estimate the plan starts from,
//! and the actuator corrects the planned input by its controller's local law on the deviation
//! it measures from the plan.
//!
//! What the controller knows of the actuator: it sends a plan every period and assumes it
//! arrived, so during an uplink gap its estimate is propagated with the input the actuator
//! would apply had every downlink packet since arrived. With `ack` on, every uplink packet
//! also carries one bit, whether the previous downlink packet arrived; on receiving it the
//! controller corrects its record of the input applied last period.

use serde::{Deserialize, Serialize};
use slk_channel::LinkParams;
use slk_core::Model;
use slk_core::mpc::{Mpc, MpcConfig};
use slk_sim::{Lqr, LqrConfig, Scenario, State, Stream};

use crate::Dmdc;
use crate::episode::{EpisodeContext, EpisodeRun, LoopRecord, run_episode};
use crate::error::{Error, Result};

/// Which controller closes the loop (the name of a [`Controller`] in results).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Clarabel MPC on the model's latent dynamics, `Q_z = Jᵀ Q_x J` at the target.
    LatentMpc,
    /// Clarabel MPC on a full-state linear model fitted from the method's own training data,
    /// started from the decoded latent estimate.
    DecodedMpc,
    /// The LQR gain of that fitted full-state model on the decoded latent estimate.
    DecodedLqr,
    /// A reference that knows the plant: the true plant's LQR on the decoded latent estimate.
    OracleLqr,
    /// The floor: the full state goes uplink, MPC on the DMDc model in state space.
    DmdcMpc,
}

impl ControllerKind {
    /// The controllers a method is credited with: each uses only what the method learned from
    /// data that crossed the link.
    pub const LEARNED: [ControllerKind; 3] =
        [ControllerKind::LatentMpc, ControllerKind::DecodedMpc, ControllerKind::DecodedLqr];

    /// Whether the controller knows the true plant (a reference row, never a method's result).
    pub fn is_oracle(self) -> bool {
        self == ControllerKind::OracleLqr
    }

    /// The controller's name in configs, files and reports (`latent-mpc`, …).
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::LatentMpc => "latent-mpc",
            ControllerKind::DecodedMpc => "decoded-mpc",
            ControllerKind::DecodedLqr => "decoded-lqr",
            ControllerKind::OracleLqr => "oracle-lqr",
            ControllerKind::DmdcMpc => "dmdc-mpc",
        }
    }
}

/// What the plant-side tracker does once the actuator has played every input of its plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AfterPlan {
    /// The reference keeps rolling through the model under the held input (default; the
    /// private link's loop, where a plan arrives nearly every period).
    #[default]
    Roll,
    /// The reference stays at the plan's predicted end state, so the tracker's law regulates
    /// the plant about where the plan left it until the next plan arrives (an unstable model
    /// rolled open loop would drag the reference, and the plant, away).
    Settle,
}

/// What the actuator does when a command is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OnLoss {
    /// Hold the last input (default).
    #[default]
    Hold,
    /// Apply zero force.
    Zero,
}

/// The MPC's weight on the last predicted state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TerminalCost {
    /// The stage weight, as docs/control.md writes the objective.
    Stage,
    /// The Riccati cost-to-go of the (latent or DMDc) model (default): the unconstrained MPC
    /// is then the infinite-horizon LQR at any horizon.
    #[default]
    Riccati,
}

/// How the latent MPC weighs the latent error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LatentWeight {
    /// `Q_z = Jᵀ Q_x J` with J the decoder's Jacobian at z* (default).
    #[default]
    Decoder,
    /// `Q_z = J⁺ᵀ Q_x J⁺` with J the encoder's Jacobian at x*: the state cost as the latent the
    /// sensor sends sees it (docs/decisions/control-defaults.md).
    Encoder,
}

/// Where the latent MPC steers each step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LatentTarget {
    /// z* = Ψ(x*), fixed (default).
    #[default]
    Fixed,
    /// The Gauss–Newton latent target of the decoded error at the estimate,
    /// `ẑ − (JᵀQ_xJ)⁻¹JᵀQ_x (Ψ⁻¹(ẑ) − x*)` with J the decoder's Jacobian at ẑ (default): the
    /// latent the decoded-state cost linearised at the estimate asks for, so that a far target,
    /// where the encoder's sigmoid flattens, still pulls (docs/decisions/control-defaults.md).
    GaussNewton,
}

/// Control-loop settings (docs/control.md defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Episodes per system (default 20).
    pub episodes: u64,
    /// MPC horizon N (default 20).
    pub horizon: usize,
    /// State weight Q_x in physical units (default diag(1, 1, 10, 1), the data controller's
    /// LQR weight; docs/decisions/control-defaults.md).
    pub q_x: [f64; 4],
    /// Input weight r (default 0.01, the data controller's).
    pub r: f64,
    /// Input-rate weight r_Δ (default 0).
    pub r_delta: f64,
    /// Actuator behaviour on a lost command (default hold).
    pub on_loss: OnLoss,
    /// Duality-gap tolerance of the MPC solves, absolute and relative (default 1e-6;
    /// docs/decisions/control-defaults.md).
    pub mpc_tol_gap: f64,
    /// Weight on the last predicted state of both MPCs (default the Riccati cost-to-go;
    /// docs/decisions/control-defaults.md).
    pub terminal: TerminalCost,
    /// How the latent MPC weighs the latent error (default through the decoder's Jacobian).
    pub latent_weight: LatentWeight,
    /// Where the latent MPC steers (default z*, fixed).
    pub latent_target: LatentTarget,
    /// Planned inputs per downlink packet, M (default 10; 1 is the loop without a buffer;
    /// docs/decisions/control-defaults.md).
    pub packet_inputs: usize,
    /// Whether each uplink packet carries one acknowledgement bit of the last downlink packet
    /// (default true).
    pub ack: bool,
    /// Plant-side tracking (default true; docs/control.md#tracking): each downlink packet also
    /// carries the estimate the plan starts from, and the actuator corrects the planned input
    /// by its controller's local law on the measured deviation from the plan
    /// (docs/decisions/control-defaults.md).
    pub tracking: bool,
    /// What the tracker does once the plan's inputs are spent (default: rolls on).
    #[serde(default)]
    pub after_plan: AfterPlan,
    /// Seed of initial states, noise and the link (default 0).
    pub seed: u64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            episodes: 20,
            horizon: 20,
            q_x: [1.0, 1.0, 10.0, 1.0],
            r: 0.01,
            r_delta: 0.0,
            on_loss: OnLoss::Hold,
            mpc_tol_gap: 1e-6,
            terminal: TerminalCost::Riccati,
            latent_weight: LatentWeight::Decoder,
            latent_target: LatentTarget::Fixed,
            packet_inputs: 10,
            ack: true,
            tracking: true,
            after_plan: AfterPlan::Roll,
            seed: 0,
        }
    }
}

impl ControlConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
        if !(1..=100_000).contains(&self.episodes) {
            return bad("control.episodes", "must be in 1..=100000");
        }
        if !(1..=200).contains(&self.horizon) {
            return bad("control.horizon", "must be in 1..=200");
        }
        if self.q_x.iter().any(|q| !(q.is_finite() && *q >= 0.0)) || self.q_x.iter().all(|&q| q == 0.0) {
            return bad("control.q_x", "must be finite, >= 0 and not all 0");
        }
        if !(self.r.is_finite() && self.r > 0.0) {
            return bad("control.r", "must be finite and > 0");
        }
        if !(self.r_delta.is_finite() && self.r_delta >= 0.0) {
            return bad("control.r_delta", "must be finite and >= 0");
        }
        if !(1..=200).contains(&self.packet_inputs) {
            return bad("control.packet_inputs", "must be in 1..=200");
        }
        if !(self.mpc_tol_gap.is_finite() && self.mpc_tol_gap > 0.0 && self.mpc_tol_gap < 1.0) {
            return bad("control.mpc_tol_gap", "must be in (0, 1)");
        }
        Ok(())
    }
}

/// A controller with the model it plans with.
#[derive(Debug, Clone, Copy)]
pub enum Controller<'a> {
    /// Clarabel MPC on the model's latent dynamics.
    LatentMpc(&'a Model),
    /// Clarabel MPC in state space on `plant` (fitted from the method's own data), from the
    /// decoded latent estimate; the latent model bridges uplink gaps.
    DecodedMpc {
        /// The latent model the sensor encodes with and the controller decodes through.
        model: &'a Model,
        /// The full-state linear model the MPC plans with.
        plant: &'a Dmdc,
    },
    /// The LQR of `plant` (fitted from the method's own data) on the decoded latent estimate;
    /// its plan is the latent model's rollout.
    DecodedLqr {
        /// The latent model the sensor encodes with and the controller decodes through.
        model: &'a Model,
        /// The full-state linear model whose LQR gain is applied.
        plant: &'a Dmdc,
    },
    /// A reference, not a method's controller: the true plant's LQR on the decoded latent
    /// estimate; its plan is the model's rollout.
    OracleLqr(&'a Model),
    /// The floor: full states uplink, MPC on the DMDc model.
    DmdcMpc(&'a Dmdc),
}

impl Controller<'_> {
    /// Its name in results.
    pub fn kind(&self) -> ControllerKind {
        match self {
            Controller::LatentMpc(_) => ControllerKind::LatentMpc,
            Controller::DecodedMpc { .. } => ControllerKind::DecodedMpc,
            Controller::DecodedLqr { .. } => ControllerKind::DecodedLqr,
            Controller::OracleLqr(_) => ControllerKind::OracleLqr,
            Controller::DmdcMpc(_) => ControllerKind::DmdcMpc,
        }
    }

    /// The latent model whose values cross the uplink (none for the full-state floor).
    pub fn latent_model(&self) -> Option<&Model> {
        match *self {
            Controller::LatentMpc(m)
            | Controller::DecodedMpc { model: m, .. }
            | Controller::DecodedLqr { model: m, .. }
            | Controller::OracleLqr(m) => Some(m),
            Controller::DmdcMpc(_) => None,
        }
    }
}

/// The outcome of one controller on one system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSummary {
    /// The controller.
    pub controller: ControllerKind,
    /// Mean score over the episodes, in [0, 1].
    pub score: f64,
    /// Mean score of the true-model LQR on the exact state over a perfect link, same episodes.
    pub reference_score: f64,
    /// Uplink packets attempted.
    pub uplink_packets: u64,
    /// Uplink packets delivered.
    pub uplink_delivered: u64,
    /// Uplink bits attempted (acknowledgement bits included).
    pub uplink_bits: u64,
    /// Downlink packets attempted.
    #[serde(default)]
    pub downlink_packets: u64,
    /// Downlink packets delivered.
    #[serde(default)]
    pub downlink_delivered: u64,
    /// Downlink bits attempted.
    #[serde(default)]
    pub downlink_bits: u64,
    /// Planned inputs per downlink packet.
    #[serde(default = "one")]
    pub packet_inputs: usize,
    /// Whether uplink packets carried the acknowledgement bit.
    #[serde(default)]
    pub ack: bool,
    /// Periods in which the actuator played a buffered input because the packet was lost.
    #[serde(default)]
    pub buffered_steps: u64,
    /// Whether the actuator tracked the plan (packets carried the plan's start estimate).
    #[serde(default)]
    pub tracking: bool,
    /// Closed-loop prediction error (percent of the reference episodes' state range; median
    /// over every start of every episode) at 10 and 20 steps: from the controller's estimate at
    /// k, its model rolled forward under the inputs the actuator then applied, against the
    /// plant's state at k + 10 and k + 20.
    #[serde(default)]
    pub loop_prediction_error: [Option<f64>; 2],
    /// Controller solves that fell back to the previous input.
    pub solver_failures: u64,
    /// Whether the latent MPC planned with the stage weight as its terminal weight because
    /// the model has no stabilising Riccati solution (asked for the Riccati terminal weight).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub terminal_fallback: bool,
    /// MPC steps the exact fast path served without an interior-point solve.
    #[serde(default)]
    pub mpc_fast_steps: u64,
    /// MPC steps in all.
    #[serde(default)]
    pub mpc_steps: u64,
    /// The first episode step by step, when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode: Option<EpisodeLog>,
}

fn one() -> usize {
    1
}

/// One closed-loop episode, step by step (k = 0..T−1 unless a field says otherwise).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct EpisodeLog {
    /// True plant states x_0..x_T.
    pub states: Vec<State>,
    /// The controller's estimate after the uplink at k: the latent ẑ_k, or the state for the
    /// full-state floor (empty before its first packet).
    pub estimates: Vec<Vec<f64>>,
    /// Commanded input u_k (the first of the plan sent at k).
    pub commanded: Vec<f64>,
    /// Input the actuator applied at k.
    pub applied: Vec<f64>,
    /// Whether the uplink packet at k arrived.
    pub uplink: Vec<bool>,
    /// Whether the downlink packet at k arrived.
    pub downlink: Vec<bool>,
    /// The packet sent at k as it went over the air (quantised): with tracking the estimate
    /// the plan starts from (d values, or the state for the floor), then the M inputs.
    #[serde(default)]
    pub packets: Vec<Vec<f64>>,
}

/// The actuator's end of packetised predictive control: the last plan received and where in
/// it the actuator is. The controller keeps a copy as its belief of the actuator.
#[derive(Debug, PartialEq)]
pub struct Actuator {
    plan: Vec<f64>,
    next: usize,
    applied: f64,
    on_loss: OnLoss,
}

impl Clone for Actuator {
    fn clone(&self) -> Self {
        Actuator { plan: self.plan.clone(), next: self.next, applied: self.applied, on_loss: self.on_loss }
    }

    fn clone_from(&mut self, source: &Self) {
        self.plan.clone_from(&source.plan);
        (self.next, self.applied, self.on_loss) = (source.next, source.applied, source.on_loss);
    }
}

impl Actuator {
    /// An actuator that has received nothing (it applies 0 until the first packet).
    pub fn new(on_loss: OnLoss) -> Self {
        Actuator { plan: Vec::new(), next: 0, applied: 0.0, on_loss }
    }

    /// Takes this period's downlink packet (`None` when lost) and returns the input applied:
    /// the packet's first input; on a loss the next buffered input, once the buffer is spent
    /// the last input held (or zero).
    pub fn receive(&mut self, packet: Option<&[f64]>) -> f64 {
        match packet {
            Some(p) if !p.is_empty() => {
                self.plan.clear();
                self.plan.extend_from_slice(p);
                self.next = 1;
                self.applied = p[0];
            }
            _ if self.next < self.plan.len() => {
                self.applied = self.plan[self.next];
                self.next += 1;
            }
            _ => {
                if self.on_loss == OnLoss::Zero {
                    self.applied = 0.0;
                }
            }
        }
        self.applied
    }

    /// The input applied last.
    pub fn applied(&self) -> f64 {
        self.applied
    }

    /// Whether inputs of the last plan remain to be played.
    pub fn buffered(&self) -> bool {
        self.next < self.plan.len()
    }
}

/// `ẑ − (JᵀQJ)⁻¹JᵀQ (Ψ⁻¹(ẑ) − x*)`, J the decoder's Jacobian at ẑ; ẑ itself when JᵀQJ is
/// singular.
pub fn gauss_newton_target(model: &Model, z: &[f32], q_x: &[f64; 4], x_star: &State) -> Result<Vec<f64>> {
    let d = model.dims().d;
    let mut x = [0f32; 4];
    model.decode(z, &mut x)?;
    let mut jac = vec![0f32; 4 * d];
    model.decoder_jacobian(z, &mut jac)?;
    let j = nalgebra::DMatrix::from_fn(4, d, |i, c| f64::from(jac[i * d + c]));
    let q = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(q_x));
    let err = nalgebra::DVector::from_fn(4, |i, _| f64::from(x[i]) - x_star[i]);
    let jtq = j.transpose() * q;
    let z0 = nalgebra::DVector::from_fn(d, |i, _| f64::from(z[i]));
    Ok(match (&jtq * &j).cholesky() {
        Some(c) => (z0 - c.solve(&(jtq * err))).iter().copied().collect(),
        None => z0.iter().copied().collect(),
    })
}

pub(crate) fn controller_label(c: &Controller<'_>) -> &'static str {
    c.kind().name()
}

/// The closed-loop prediction error at `depth`, one value per start k:
/// `100 · ‖x̃_{k+depth} − x_{k+depth}‖ / range`, where `roll(k, u_k..u_{k+depth−1})` is the
/// controller's prediction from its estimate at k under the inputs applied; starts whose
/// estimate is missing (`roll` gives `None`) or whose prediction is not finite are skipped.
pub fn loop_prediction_errors(
    states: &[State],
    applied: &[f64],
    depth: usize,
    range: f64,
    mut roll: impl FnMut(usize, &[f64]) -> Option<State>,
) -> Vec<f64> {
    let mut out = Vec::new();
    if range <= 0.0 {
        return out;
    }
    for k in 0..applied.len().saturating_sub(depth - 1) {
        let Some(truth) = states.get(k + depth) else { break };
        let Some(pred) = roll(k, &applied[k..k + depth]) else { continue };
        let e = (0..4).map(|i| (pred[i] - truth[i]).powi(2)).sum::<f64>().sqrt();
        if e.is_finite() {
            out.push(100.0 * e / range);
        }
    }
    out
}

/// The median of `v` (None when empty): robust to the few starts of a failed episode whose
/// states run to ±10⁶.
fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// The latent MPC of `model` towards `x_star` with the weight `cfg.latent_weight` asks for.
/// A model without a stabilising Riccati solution (a learned pair that cannot be stabilised)
/// gets the stage weight as its terminal weight instead of an error; `Mpc::config` tells.
pub fn latent_mpc(model: &Model, x_star: &State, cfg: &ControlConfig, mpc_cfg: MpcConfig) -> Result<Mpc> {
    let riccati = mpc_cfg.terminal == slk_core::mpc::Terminal::Riccati;
    match latent_mpc_as_asked(model, x_star, cfg, mpc_cfg.clone()) {
        Err(Error::Mpc(slk_core::mpc::MpcError::InvalidConfig { field: "terminal", .. })) if riccati => {
            let stage = MpcConfig { terminal: slk_core::mpc::Terminal::Stage, ..mpc_cfg };
            latent_mpc_as_asked(model, x_star, cfg, stage)
        }
        built => built,
    }
}

fn latent_mpc_as_asked(
    model: &Model,
    x_star: &State,
    cfg: &ControlConfig,
    mpc_cfg: MpcConfig,
) -> Result<Mpc> {
    match cfg.latent_weight {
        LatentWeight::Decoder => Ok(Mpc::for_model(model, &x_star.map(|v| v as f32), &cfg.q_x, mpc_cfg)?),
        LatentWeight::Encoder => {
            let d = model.dims().d;
            let q_z = crate::encoder_weight(model, x_star, &cfg.q_x)?;
            let a: Vec<f64> = model.koopman_a().iter().map(|&v| f64::from(v)).collect();
            let b: Vec<f64> = model.koopman_b().iter().map(|&v| f64::from(v)).collect();
            let mut mpc = Mpc::new(&a, &b, &q_z, d, 1, mpc_cfg)?;
            let mut z_star = vec![0f32; d];
            model.encode(&x_star.map(|v| v as f32), &mut z_star)?;
            mpc.set_target(&z_star.iter().map(|&v| f64::from(v)).collect::<Vec<_>>())?;
            Ok(mpc)
        }
    }
}

/// The MPC settings of `cfg` for an actuator bounded by `u_max`: what every controller of the
/// loop (and the Python package's `slk.Mpc`) solves with.
pub fn mpc_config(cfg: &ControlConfig, u_max: f64) -> MpcConfig {
    MpcConfig {
        horizon: cfg.horizon,
        r: cfg.r,
        r_delta: cfg.r_delta,
        u_max,
        tol_gap: cfg.mpc_tol_gap,
        terminal: match cfg.terminal {
            TerminalCost::Stage => slk_core::mpc::Terminal::Stage,
            TerminalCost::Riccati => slk_core::mpc::Terminal::Riccati,
        },
        ..Default::default()
    }
}

/// The state-space MPC of `plant` towards `x_star` with the diagonal weight `cfg.q_x`: the
/// floor's, and the decoded controllers' on their fitted model.
pub fn state_mpc(plant: &Dmdc, x_star: &State, cfg: &ControlConfig, mpc_cfg: MpcConfig) -> Result<Mpc> {
    let a: Vec<f64> = plant.a.iter().flatten().copied().collect();
    let q: Vec<f64> = (0..16).map(|k| if k % 5 == 0 { cfg.q_x[k / 5] } else { 0.0 }).collect();
    let mut mpc = Mpc::new(&a, &plant.b, &q, 4, 1, mpc_cfg)?;
    mpc.set_target(x_star)?;
    Ok(mpc)
}

/// The LQR of the fitted full-state model `plant` at `x_star`, with the data controller's
/// weights `cfg` (the oracle's, so that the two differ by the model alone).
pub fn fitted_lqr(plant: &Dmdc, cfg: &LqrConfig, x_star: State) -> Result<Lqr> {
    let a = nalgebra::Matrix4::from_fn(|i, j| plant.a[i][j]);
    let b = nalgebra::Vector4::from_column_slice(&plant.b);
    Ok(Lqr::design(a, b, x_star, cfg)?)
}

/// Runs `cfg.episodes` episodes of `scenario` with `controller` over a link of `link`.
pub fn run_control(
    scenario: &Scenario,
    controller: Controller<'_>,
    link: &LinkParams,
    cfg: &ControlConfig,
) -> Result<ControlSummary> {
    run_control_recorded(scenario, controller, link, cfg, false)
}

/// Closed-loop prediction depths of [`ControlSummary::loop_prediction_error`].
pub const LOOP_DEPTHS: [usize; 2] = [10, 20];

/// [`run_control`], keeping the first episode step by step in the summary when `record`.
/// Episode e draws its initial state and noise from [`Stream::Episode`] and its link from
/// [`Stream::EpisodeLink`], never from a data or training stream. (Over 80 lines on purpose:
/// the controller's set-up, the episodes, then the summary's sums and means.)
pub fn run_control_recorded(
    scenario: &Scenario,
    controller: Controller<'_>,
    link: &LinkParams,
    cfg: &ControlConfig,
    record: bool,
) -> Result<ControlSummary> {
    run_control_in(scenario, controller, link, cfg, record, scenario.setpoint(), 0.0)
}

/// How the sensor and the controllers share a goal moved at run time from the rule's β.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GoalFrame {
    /// The sensor encodes the state as it is and the controllers target the moved set-point
    /// (β + Δ, 0, 0, 0): the models must describe positions around the new goal.
    Absolute,
    /// The sensor encodes the deviation from the goal, the state with its cart position moved
    /// by −Δ, and the controllers target the trained set-point: the models see the positions
    /// they were trained around (the cart's dynamics do not depend on where it stands).
    Relative,
}

/// [`run_control`] with the rule's target moved by `delta` metres at run time (no model is
/// retrained): the plant, its score and the reference follow β + Δ; `frame` says what the
/// sensor encodes and what the controllers aim at.
pub fn run_control_goal(
    scenario: &Scenario,
    controller: Controller<'_>,
    link: &LinkParams,
    cfg: &ControlConfig,
    delta: f64,
    frame: GoalFrame,
) -> Result<ControlSummary> {
    if !delta.is_finite() {
        return Err(Error::InvalidConfig {
            field: "goal delta",
            reason: format!("must be finite, is {delta}"),
        });
    }
    let mut moved = *scenario;
    moved.system.beta += delta;
    match frame {
        GoalFrame::Absolute => run_control_in(&moved, controller, link, cfg, false, moved.setpoint(), 0.0),
        GoalFrame::Relative => {
            run_control_in(&moved, controller, link, cfg, false, scenario.setpoint(), delta)
        }
    }
}

/// The MPC and the LQR gain `controller` plans and tracks with on `scenario` (its rule
/// follower `rf`), aiming at `xs`.
pub(crate) fn controller_parts(
    scenario: &Scenario,
    rf: &slk_sim::RuleFollower,
    controller: Controller<'_>,
    cfg: &ControlConfig,
    xs: State,
) -> Result<(Option<Mpc>, Option<Lqr>)> {
    let mpc_cfg = mpc_config(cfg, rf.plant.u_max());
    let mpc = match controller {
        Controller::LatentMpc(m) => Some(latent_mpc(m, &xs, cfg, mpc_cfg)?),
        Controller::DmdcMpc(m) | Controller::DecodedMpc { plant: m, .. } => {
            Some(state_mpc(m, &xs, cfg, mpc_cfg)?)
        }
        Controller::DecodedLqr { .. } | Controller::OracleLqr(_) => None,
    };
    let lqr = match controller {
        Controller::OracleLqr(_) if rf.lqr.setpoint() == xs => Some(rf.lqr.clone()),
        Controller::OracleLqr(_) => Some(Lqr::for_plant(&rf.plant, xs[0], &scenario.lqr)?),
        Controller::DecodedLqr { plant, .. } | Controller::DecodedMpc { plant, .. } => {
            Some(fitted_lqr(plant, &scenario.lqr, xs)?)
        }
        Controller::LatentMpc(_) | Controller::DmdcMpc(_) => None,
    };
    Ok((mpc, lqr))
}

/// The loop of `scenario` with the controllers aiming at `xs` and the sensor reading the cart
/// position less `shift`.
fn run_control_in(
    scenario: &Scenario,
    controller: Controller<'_>,
    link: &LinkParams,
    cfg: &ControlConfig,
    record: bool,
    xs: State,
    shift: f64,
) -> Result<ControlSummary> {
    cfg.validate()?;
    let rf = scenario.rule_follower()?;
    let asked_terminal = mpc_config(cfg, rf.plant.u_max()).terminal;
    let (mut mpc, lqr) = controller_parts(scenario, &rf, controller, cfg, xs)?;
    let m_inputs = cfg.packet_inputs;
    let mut summary = ControlSummary {
        controller: controller.kind(),
        score: 0.0,
        reference_score: 0.0,
        uplink_packets: 0,
        uplink_delivered: 0,
        uplink_bits: 0,
        downlink_packets: 0,
        downlink_delivered: 0,
        downlink_bits: 0,
        packet_inputs: m_inputs,
        ack: cfg.ack,
        buffered_steps: 0,
        tracking: cfg.tracking,
        loop_prediction_error: [None, None],
        solver_failures: 0,
        terminal_fallback: mpc.as_ref().is_some_and(|m| m.config().terminal != asked_terminal),
        mpc_fast_steps: 0,
        mpc_steps: 0,
        episode: None,
    };
    let ctx =
        EpisodeContext { scenario, controller, link, cfg, rf: &rf, lqr: lqr.as_ref(), x_star: xs, shift };
    let mut ideal_states = Vec::new();
    let mut episodes = Vec::new();
    for e in 0..cfg.episodes {
        let mut run = run_episode(&ctx, mpc.as_mut(), e, record && e == 0)?;
        summary.reference_score += run.reference_score;
        ideal_states.append(&mut run.ideal_states);
        summary.score += scenario.score.score(&run.record.states, scenario.system.beta);
        let ledger = run.ledger;
        summary.uplink_packets += ledger.uplink.packets_attempted;
        summary.uplink_delivered += ledger.uplink.packets_delivered;
        summary.uplink_bits +=
            ledger.uplink.bits_attempted + if cfg.ack { ledger.uplink.packets_attempted } else { 0 };
        summary.downlink_packets += ledger.downlink.packets_attempted;
        summary.downlink_delivered += ledger.downlink.packets_delivered;
        summary.downlink_bits += ledger.downlink.bits_attempted;
        summary.buffered_steps += run.record.buffered_steps;
        summary.mpc_steps += run.record.mpc_steps;
        if let Some(mut l) = run.record.log.take() {
            l.states = run.record.states.clone();
            summary.episode = Some(l);
        }
        episodes.push(run);
    }
    let n = cfg.episodes.max(1) as f64;
    summary.score /= n;
    summary.reference_score /= n;
    summary.solver_failures = mpc.as_ref().map_or(0, Mpc::failures);
    summary.mpc_fast_steps = mpc.as_ref().map_or(0, Mpc::fast_steps);
    if shift != 0.0 {
        // The controllers predict in the goal's frame.
        for run in &mut episodes {
            run.record.states.iter_mut().for_each(|x| x[0] -= shift);
        }
    }
    summary.loop_prediction_error = loop_errors(&controller, &episodes, state_range_of(&ideal_states));
    Ok(summary)
}

/// Episode `e`'s initial state and the generator its process noise then draws from
/// ([`Stream::Episode`] of `seed`).
pub fn episode_start(scenario: &Scenario, seed: u64, e: u64) -> (State, slk_sim::SimRng) {
    let mut rng = Stream::Episode { system: scenario.system.id, index: e }.rng(seed);
    let x0 = scenario.initial.sample(&mut rng);
    (x0, rng)
}

/// The closed-loop prediction error at [`LOOP_DEPTHS`]: the median over every start of every
/// episode of the controller's own model rolled from its estimate under the applied inputs.
/// Each start is rolled once, to the deepest depth it reaches, and read at every depth on the
/// way: the predictions and starts of [`loop_prediction_errors`] at each depth.
fn loop_errors(controller: &Controller<'_>, episodes: &[EpisodeRun], range: f64) -> [Option<f64>; 2] {
    let mut all: [Vec<f64>; 2] = Default::default();
    if range > 0.0 {
        for LoopRecord { states, estimates, applied, .. } in episodes.iter().map(|e| &e.record) {
            for k in 0..applied.len() {
                // The depths with their inputs applied and their true state recorded.
                let reach = LOOP_DEPTHS.map(|depth| k + depth <= applied.len() && k + depth < states.len());
                let Some(deepest) =
                    LOOP_DEPTHS.iter().zip(reach).filter(|(_, r)| *r).map(|(d, _)| *d).next_back()
                else {
                    break; // a later start reaches no depth either
                };
                let Some(est) = estimates.get(k).filter(|v| !v.is_empty()) else { continue };
                let preds = rollout_at(controller, est, &applied[k..k + deepest]);
                for (j, depth) in LOOP_DEPTHS.into_iter().enumerate() {
                    if !reach[j] {
                        continue;
                    }
                    let (pred, truth) = (preds[j], states[k + depth]);
                    let e = (0..4).map(|i| (pred[i] - truth[i]).powi(2)).sum::<f64>().sqrt();
                    if e.is_finite() {
                        all[j].push(100.0 * e / range);
                    }
                }
            }
        }
    }
    all.map(median)
}

/// The controller's predictions from its estimate `est` under `us` at each of
/// [`LOOP_DEPTHS`] (NaN where `us` is shorter), from one rollout.
fn rollout_at(controller: &Controller<'_>, est: &[f64], us: &[f64]) -> [State; 2] {
    match controller {
        Controller::DmdcMpc(dmdc) => dmdc.predict_at(&[est[0], est[1], est[2], est[3]], us, LOOP_DEPTHS),
        Controller::DecodedMpc { plant, .. } | Controller::DecodedLqr { plant, .. } => {
            plant.predict_at(&[est[0], est[1], est[2], est[3]], us, LOOP_DEPTHS)
        }
        Controller::LatentMpc(m) | Controller::OracleLqr(m) => {
            // A belief wider than any latent is no model's: the rollout refuses it as well.
            let mut z = [0f32; slk_core::layout::MAX_D + 1];
            let z = &mut z[..est.len().min(slk_core::layout::MAX_D + 1)];
            z.iter_mut().zip(est).for_each(|(a, &b)| *a = b as f32);
            crate::latent_rollout_at(m, z, us, LOOP_DEPTHS)
        }
    }
}

/// `‖max(x) − min(x)‖₂` over `states`.
fn state_range_of(states: &[State]) -> f64 {
    let (mut lo, mut hi) = ([f64::INFINITY; 4], [f64::NEG_INFINITY; 4]);
    for x in states {
        for i in 0..4 {
            lo[i] = lo[i].min(x[i]);
            hi[i] = hi[i].max(x[i]);
        }
    }
    (0..4).map(|i| (hi[i] - lo[i]).powi(2)).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_model_without_a_stabilising_riccati_solution_gets_the_stage_terminal_weight() {
        use slk_core::layout::{Dims, Section};
        let dims = Dims { p: 4, q: 1, d: 2, h1: 8 };
        let m = slk_core::testing::random_model(dims, false, 7);
        // Unstable A and no input: (A, B) cannot be stabilised.
        let (d_a, d_b) = ([1.5f32, 0.0, 0.0, 1.2], [0f32; 2]);
        let parts = slk_core::ModelParts {
            dims,
            x_mean: m.section(Section::XMean),
            x_std: m.section(Section::XStd),
            u_scale: m.section(Section::UScale),
            enc_w1: m.section(Section::EncW1),
            enc_b1: m.section(Section::EncB1),
            enc_w2: m.section(Section::EncW2),
            enc_b2: m.section(Section::EncB2),
            dec_w1: m.section(Section::DecW1),
            dec_b1: m.section(Section::DecB1),
            dec_w2: m.section(Section::DecW2),
            dec_b2: m.section(Section::DecB2),
            d_a: &d_a,
            d_b: &d_b,
            lsk: None,
        };
        let model = Model::from_parts(&parts).unwrap();
        let cfg = ControlConfig { latent_weight: LatentWeight::Decoder, ..ControlConfig::default() };
        let riccati =
            MpcConfig { terminal: slk_core::mpc::Terminal::Riccati, u_max: 10.0, ..Default::default() };
        let x_star = [0.0; 4];
        // As asked, the Riccati terminal weight does not exist ...
        assert!(latent_mpc_as_asked(&model, &x_star, &cfg, riccati.clone()).is_err());
        // ... so the controller plans with the stage weight and says so.
        let mpc = latent_mpc(&model, &x_star, &cfg, riccati).unwrap();
        assert_eq!(mpc.config().terminal, slk_core::mpc::Terminal::Stage);
        assert_eq!(mpc.terminal_weight(), mpc.weight());
        // A stabilisable model keeps the Riccati weight.
        let good = slk_core::testing::random_model(dims, false, 7);
        let riccati =
            MpcConfig { terminal: slk_core::mpc::Terminal::Riccati, u_max: 10.0, ..Default::default() };
        let mpc = latent_mpc(&good, &x_star, &cfg, riccati).unwrap();
        assert_eq!(mpc.config().terminal, slk_core::mpc::Terminal::Riccati);
    }

    #[test]
    fn the_actuator_plays_its_buffer_through_losses_then_holds_or_zeroes() {
        let mut a = Actuator::new(OnLoss::Hold);
        assert_eq!(a.receive(None), 0.0);
        assert_eq!(a.receive(Some(&[1.0, 2.0, 3.0])), 1.0);
        assert_eq!(a.receive(None), 2.0);
        assert_eq!(a.receive(None), 3.0);
        assert_eq!(a.receive(None), 3.0);
        assert_eq!(a.receive(Some(&[4.0, 5.0, 6.0])), 4.0);
        assert_eq!(a.receive(Some(&[7.0, 8.0, 9.0])), 7.0);
        assert_eq!(a.receive(None), 8.0);
        let mut z = Actuator::new(OnLoss::Zero);
        assert_eq!(z.receive(Some(&[1.0, 2.0])), 1.0);
        assert_eq!(z.receive(None), 2.0);
        assert_eq!(z.receive(None), 0.0);
        // M = 1 is hold-last (or zero) on a loss, the loop before packetised control.
        let mut h = Actuator::new(OnLoss::Hold);
        assert_eq!(h.receive(Some(&[1.5])), 1.5);
        assert_eq!(h.receive(None), 1.5);
    }

    #[test]
    fn loop_prediction_error_is_zero_for_the_true_model_of_a_linear_plant() {
        // x_{k+1} = A x_k + B u_k, exactly the model the controller rolls.
        let a = [[1.0, 0.1, 0.0, 0.0], [0.0, 1.0, 0.1, 0.0], [0.0, 0.0, 0.9, 0.1], [0.0, 0.0, 0.0, 0.95]];
        let b = [0.0, 0.0, 0.1, 0.5];
        let step = |x: &State, u: f64| -> State {
            let mut y = [0.0; 4];
            for i in 0..4 {
                y[i] = (0..4).map(|j| a[i][j] * x[j]).sum::<f64>() + b[i] * u;
            }
            y
        };
        let applied: Vec<f64> = (0..60).map(|k| (k as f64 * 0.3).sin()).collect();
        let mut states = vec![[1.0, -0.5, 0.2, 0.0]];
        for &u in &applied {
            let next = step(states.last().unwrap(), u);
            states.push(next);
        }
        let roll = |k: usize, us: &[f64]| Some(us.iter().fold(states[k], |x, &u| step(&x, u)));
        let e = loop_prediction_errors(&states, &applied, 10, 1.0, roll);
        assert_eq!(e.len(), 51);
        assert!(median(e).unwrap() < 1e-12);
        // A wrong model shows.
        let wrong = |k: usize, us: &[f64]| Some(us.iter().fold(states[k], |x, &u| step(&x, 0.5 * u)));
        assert!(median(loop_prediction_errors(&states, &applied, 10, 1.0, wrong)).unwrap() > 0.1);
        assert_eq!(median(vec![3.0, 1.0, 2.0, 1e300]), Some(2.5));
    }
}
