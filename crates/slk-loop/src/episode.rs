//! One plant's closed loop, period by period: the sensor's packet, the controller's estimate
//! and plan, the actuator's buffer and tracker, the plant's step. [`PlantLoop`] is the one
//! loop every runner drives: the private link of [`crate::run_control`] and the shared cell of
//! [`crate::fleet`] decide only which packets arrive.

use slk_channel::{Direction, LinkParams, Quantization};
use slk_core::layout::MAX_D;
use slk_core::mpc::Mpc;
use slk_core::{Model, Predictor};
use slk_sim::{CartPole, Lqr, RuleFollower, Scenario, SimRng, State};

use crate::Dmdc;
use crate::control::{
    Actuator, AfterPlan, ControlConfig, Controller, EpisodeLog, LatentTarget, controller_label,
    episode_start, gauss_newton_target,
};
use crate::error::{Error, Result};
use crate::plant_side::{PlantSide, episode_link, sensor_payload};
use crate::tracking::{TrackLaw, Tracker};

/// The controller's estimate of the plant.
#[derive(Debug)]
pub(crate) enum Estimate<'a> {
    Latent {
        model: &'a Model,
        pred: Predictor,
    },
    State {
        dmdc: &'a Dmdc,
        x: Option<State>,
    },
    /// The decoded controllers' state estimate: the decoded latent when one arrives, else the
    /// fitted full-state model's prediction.
    Decoded {
        model: &'a Model,
        plant: &'a Dmdc,
        x: State,
    },
}

impl Estimate<'_> {
    fn values(&self) -> Vec<f64> {
        let mut v = Vec::new();
        self.append_values(&mut v);
        v
    }

    /// Appends the estimate's values (none for the floor before its first state) to `out`.
    fn append_values(&self, out: &mut Vec<f64>) {
        match self {
            Estimate::Latent { pred, .. } => out.extend(pred.estimate().iter().map(|&v| f64::from(v))),
            Estimate::State { x, .. } => out.extend_from_slice(x.as_ref().map_or(&[][..], |v| &v[..])),
            Estimate::Decoded { x, .. } => out.extend_from_slice(x),
        }
    }
}

/// The plan of `m` inputs from the estimate: the MPC's first m inputs (its first alone when the
/// solve fell back), or the decoded LQR along the model's rollout, into `out` (cleared first);
/// `steps` counts MPC steps.
#[allow(clippy::too_many_arguments)] // one controller step's inputs; a struct would only rename them
pub(crate) fn plan(
    controller: &Controller<'_>,
    mpc: Option<&mut Mpc>,
    est: &Estimate<'_>,
    plant: &CartPole,
    lqr: Option<&Lqr>,
    u_prev: f64,
    m: usize,
    steps: &mut u64,
    target: Option<(&[f64; 4], &State)>,
    out: &mut Vec<f64>,
) -> Result<()> {
    let u_max = plant.u_max();
    out.clear();
    let mut from_mpc = |mpc: &mut Mpc, z: &[f64], out: &mut Vec<f64>| -> Result<()> {
        let mut u0 = [0.0];
        let step = mpc.step_into(z, &[u_prev], &mut u0)?;
        *steps += 1;
        out.push(u0[0]);
        if m > 1
            && step.status.is_ok()
            && let Some(all) = mpc.planned_inputs()
        {
            out.extend(all.iter().skip(1).take(m - 1).map(|u| u.clamp(-u_max, u_max)));
        }
        Ok(())
    };
    match (controller, est, mpc) {
        (Controller::LatentMpc(model), Estimate::Latent { pred, .. }, Some(mpc)) => {
            let mut z = [0.0; MAX_D];
            let z = &mut z[..pred.estimate().len()];
            z.iter_mut().zip(pred.estimate()).for_each(|(z, &v)| *z = f64::from(v));
            if let Some((q_x, x_star)) = target {
                mpc.set_target(&gauss_newton_target(model, pred.estimate(), q_x, x_star)?)?;
            }
            from_mpc(mpc, z, out)
        }
        (Controller::DmdcMpc(_), Estimate::State { x, .. }, Some(mpc)) => match x {
            Some(x) => from_mpc(mpc, x, out),
            None => {
                out.push(0.0);
                Ok(())
            }
        },
        (Controller::DecodedMpc { .. }, Estimate::Decoded { x, .. }, Some(mpc)) => from_mpc(mpc, x, out),
        (Controller::DecodedLqr { .. }, Estimate::Decoded { plant: fitted, x, .. }, _) if lqr.is_some() => {
            let lqr = lqr.expect("guarded");
            let mut xj = *x;
            for j in 0..m {
                let u = plant.saturate(lqr.control(&xj));
                out.push(u);
                if j + 1 < m {
                    xj = fitted.predict(&xj, &[u]);
                }
            }
            Ok(())
        }
        (Controller::OracleLqr(model), Estimate::Latent { pred, .. }, _) if lqr.is_some() => {
            let lqr = lqr.expect("guarded");
            let d = model.dims().d;
            let (mut z, mut next, mut xh) = ([0f32; MAX_D], [0f32; MAX_D], [0f32; 4]);
            z[..d].copy_from_slice(pred.estimate());
            for j in 0..m {
                model.decode(&z[..d], &mut xh)?;
                let u = plant.saturate(lqr.control(&xh.map(f64::from)));
                out.push(u);
                if j + 1 < m {
                    model.predict(&z[..d], &[u as f32], &mut next[..d])?;
                    z[..d].copy_from_slice(&next[..d]);
                }
            }
            Ok(())
        }
        _ => Err(Error::Controller { controller: controller_label(controller), reason: "no planner".into() }),
    }
}

/// What one plant's loop is run with: its controller and everything the controller and the
/// plant side share.
#[derive(Debug, Clone, Copy)]
pub struct LoopSetup<'a> {
    /// The controller and the models it plans with.
    pub controller: Controller<'a>,
    /// Loop settings (packet length, acknowledgement, tracking, MPC weights).
    pub cfg: &'a ControlConfig,
    /// The true plant.
    pub plant: &'a CartPole,
    /// The gain the decoded controllers apply and track with (the fitted model's, or the
    /// oracle's true one).
    pub lqr: Option<&'a Lqr>,
    /// Where the controllers steer.
    pub x_star: State,
    /// What the sensor subtracts from the cart position (a goal in the relative frame).
    pub shift: f64,
}

/// One plant's closed loop, driven one sampling period at a time: [`PlantLoop::sense`] (the
/// uplink payload), [`PlantLoop::receive_uplink`], [`PlantLoop::command`] (the downlink
/// packet) or [`PlantLoop::skip_command`], then [`PlantLoop::actuate`]. Whoever drives it
/// decides which packets arrive and may quantise them in place between the calls.
#[derive(Debug)]
pub struct PlantLoop<'a> {
    setup: LoopSetup<'a>,
    est: Estimate<'a>,
    side: PlantSide,
    tracker: Option<Tracker<'a>>,
    /// The controller's record of the actuator after this period's send, and before it (for
    /// the acknowledgement to correct).
    belief: Actuator,
    belief_before: Actuator,
    last_plan: Vec<f64>,
    last_down: bool,
    buffered_steps: u64,
    mpc_steps: u64,
    states: Vec<State>,
    estimates: Vec<Vec<f64>>,
    applied: Vec<f64>,
    log: Option<EpisodeLog>,
    /// This period's uplink payload, what the plant side measured, the plan and the packet.
    payload: Vec<f64>,
    measured: Vec<f64>,
    planned: Vec<f64>,
    packet: Vec<f64>,
    reference_len: usize,
    uplink_delivered: bool,
    /// How the downlink codes each planned input, when the controller plans in that coding.
    input_coding: Option<Quantization>,
    /// Whether the actuator held its input last period because its plan was spent.
    spent: bool,
}

/// What a finished [`PlantLoop`] leaves.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LoopRecord {
    /// True states x_0.. (cut where they left the finite numbers).
    pub states: Vec<State>,
    /// The controller's estimate after the uplink at every k.
    pub estimates: Vec<Vec<f64>>,
    /// The input the actuator applied at every k.
    pub applied: Vec<f64>,
    /// Periods in which the actuator played a buffered input because no packet arrived.
    pub buffered_steps: u64,
    /// MPC solves.
    pub mpc_steps: u64,
    /// The loop step by step, when asked for.
    pub log: Option<EpisodeLog>,
}

impl<'a> PlantLoop<'a> {
    /// A loop from the plant state `x0`, its process noise drawn from `rng`; `mpc` is the
    /// controller's MPC when it has one (its LQR gain is the tracker's law); `record` keeps the
    /// loop step by step.
    pub fn new(
        setup: LoopSetup<'a>,
        mpc: Option<&Mpc>,
        x0: State,
        rng: SimRng,
        record: bool,
    ) -> Result<Self> {
        let LoopSetup { controller, cfg, lqr, x_star, .. } = setup;
        let est = match controller {
            Controller::DecodedMpc { model, plant } | Controller::DecodedLqr { model, plant } => {
                Estimate::Decoded { model, plant, x: x_star }
            }
            Controller::LatentMpc(model) | Controller::OracleLqr(model) => {
                let mut z_star = vec![0f32; model.dims().d];
                model.encode(&x_star.map(|v| v as f32), &mut z_star)?;
                Estimate::Latent { model, pred: Predictor::with_initial(model, &z_star)? }
            }
            Controller::DmdcMpc(dmdc) => Estimate::State { dmdc, x: None },
        };
        let tracker = match (cfg.tracking, controller, mpc) {
            (false, ..) => None,
            (true, Controller::LatentMpc(model), Some(m)) => Some(TrackLaw::Latent {
                model,
                gain: m.lqr_gain().map_or(vec![0.0; model.dims().d], <[f64]>::to_vec),
            }),
            (true, Controller::DecodedMpc { plant, .. }, Some(m)) => Some(TrackLaw::State {
                dmdc: plant,
                gain: m
                    .lqr_gain()
                    .map(<[f64]>::to_vec)
                    .or(lqr.map(|l| l.gain().to_vec()))
                    .unwrap_or(vec![0.0; 4]),
            }),
            (true, Controller::DecodedLqr { plant, .. }, _) => {
                Some(TrackLaw::State { dmdc: plant, gain: lqr.map_or(vec![0.0; 4], |l| l.gain().to_vec()) })
            }
            (true, Controller::OracleLqr(model), _) => {
                Some(TrackLaw::Decoded { model, gain: lqr.map_or([0.0; 4], Lqr::gain) })
            }
            (true, Controller::DmdcMpc(dmdc), Some(m)) => {
                Some(TrackLaw::State { dmdc, gain: m.lqr_gain().map_or(vec![0.0; 4], <[f64]>::to_vec) })
            }
            (true, ..) => None,
        }
        .map(Tracker::new);
        let actuator = Actuator::new(cfg.on_loss);
        Ok(PlantLoop {
            setup,
            est,
            belief: actuator.clone(),
            belief_before: actuator,
            side: PlantSide::from_parts(x0, rng, cfg.on_loss),
            tracker,
            last_plan: Vec::new(),
            last_down: false,
            buffered_steps: 0,
            mpc_steps: 0,
            states: vec![x0],
            estimates: Vec::new(),
            applied: Vec::new(),
            log: record.then(EpisodeLog::default),
            payload: Vec::new(),
            measured: Vec::new(),
            planned: Vec::new(),
            packet: Vec::new(),
            reference_len: 0,
            uplink_delivered: false,
            input_coding: None,
            spent: false,
        })
    }

    /// Codes every planned input with `coding` before the controller records and sends it (the
    /// downlink's input quantiser), so that its record of the actuator is what the actuator gets.
    pub fn set_input_coding(&mut self, coding: Quantization) {
        self.input_coding = Some(coding);
    }

    /// The plant's true state now.
    pub fn state(&self) -> &State {
        self.side.state()
    }

    /// Sampling periods run so far.
    pub fn period(&self) -> usize {
        self.side.period()
    }

    /// The sensor's uplink payload this period (the latent, or the state for the floor), for
    /// the link to quantise in place; also takes what the plant side measures for its tracker.
    pub fn sense(&mut self) -> Result<&mut [f64]> {
        let x = self.side.state();
        let xm = [x[0] - self.setup.shift, x[1], x[2], x[3]];
        let sensor = match &self.est {
            Estimate::Latent { model, .. } | Estimate::Decoded { model, .. } => Some(*model),
            Estimate::State { .. } => None,
        };
        sensor_payload(sensor, &xm, &mut self.payload)?;
        // What the plant side measures (the tracker's input) before the link quantises it.
        // The decoded controllers' tracker corrects on the sensor's own latent decoded, so the
        // plant side knows no more of the state than the uplink carries.
        match &self.est {
            Estimate::Decoded { model, .. } => {
                let xd = decode_values(model, &self.payload)?;
                self.measured.clear();
                self.measured.extend(xd.iter().map(|&v| f64::from(v)));
            }
            _ => self.measured.clone_from(&self.payload),
        }
        Ok(&mut self.payload)
    }

    /// How far what the plant side measures departs from what the controller's last plan
    /// predicts: `|K (m − m_ref)|`, the correction its tracker would apply (N); `None` before
    /// any plan arrived or without tracking. Call after [`PlantLoop::sense`].
    pub fn deviation(&self) -> Result<Option<f64>> {
        match &self.tracker {
            Some(t) => t.deviation(&self.measured),
            None => Ok(None),
        }
    }

    /// The controller's side of this period's uplink: the estimate from the payload as
    /// received (when `delivered`), else propagated by the model under the input it believes
    /// the actuator applied.
    pub fn receive_uplink(&mut self, delivered: bool) -> Result<()> {
        let cfg = self.setup.cfg;
        self.uplink_delivered = delivered;
        if cfg.ack && delivered && self.side.period() > 0 {
            self.belief.clone_from(&self.belief_before);
            self.belief.receive(self.last_down.then_some(self.last_plan.as_slice()));
        }
        let u_prev = self.belief.applied();
        let payload = &self.payload;
        match (&mut self.est, delivered) {
            (Estimate::Latent { pred, .. }, true) => {
                let mut z = [0f32; MAX_D];
                let z = &mut z[..payload.len().min(MAX_D)];
                z.iter_mut().zip(payload).for_each(|(z, &v)| *z = v as f32);
                pred.observe(z)?
            }
            (Estimate::Latent { model, pred }, false) => pred.propagate(model, &[u_prev as f32])?,
            (Estimate::State { x: xhat, .. }, true) => {
                *xhat = Some([payload[0], payload[1], payload[2], payload[3]])
            }
            (Estimate::State { dmdc, x: xhat }, false) => {
                if let Some(prev) = xhat {
                    *xhat = Some(dmdc.predict(prev, &[u_prev]));
                }
            }
            (Estimate::Decoded { model, x: xhat, .. }, true) => {
                *xhat = decode_values(model, payload)?.map(f64::from);
            }
            (Estimate::Decoded { plant, x: xhat, .. }, false) => *xhat = plant.predict(xhat, &[u_prev]),
        }
        self.estimates.push(self.est.values());
        Ok(())
    }

    /// The controller's plan from its estimate and the downlink packet that carries it (with
    /// tracking led by the estimate the plan starts from, [`PlantLoop::reference_len`] values),
    /// for the link to quantise in place. `mpc` is the controller's MPC when it has one.
    pub fn command(&mut self, mpc: Option<&mut Mpc>) -> Result<&mut [f64]> {
        let LoopSetup { controller, cfg, plant, lqr, x_star, .. } = self.setup;
        let u_prev = self.belief.applied();
        let target = (cfg.latent_target == LatentTarget::GaussNewton).then_some((&cfg.q_x, &x_star));
        plan(
            &controller,
            mpc,
            &self.est,
            plant,
            lqr,
            u_prev,
            cfg.packet_inputs,
            &mut self.mpc_steps,
            target,
            &mut self.planned,
        )?;
        if let Some(q) = &self.input_coding {
            q.apply_all(&mut self.planned);
        }
        self.belief_before.clone_from(&self.belief);
        self.belief.receive(Some(&self.planned));
        // With tracking the packet leads with the estimate the plan starts from (none before the
        // floor's first state).
        self.packet.clear();
        if self.tracker.is_some() {
            self.est.append_values(&mut self.packet);
        }
        self.reference_len = self.packet.len();
        self.packet.extend_from_slice(&self.planned);
        Ok(&mut self.packet)
    }

    /// This period's downlink packet, for the link to quantise in place (empty before
    /// [`PlantLoop::command`] or after [`PlantLoop::skip_command`]).
    pub fn packet_mut(&mut self) -> &mut [f64] {
        &mut self.packet
    }

    /// Values of this period's packet that lead it as the tracker's reference.
    pub fn reference_len(&self) -> usize {
        self.reference_len
    }

    /// Whether the uplink packet of this period arrived.
    pub fn uplink_delivered(&self) -> bool {
        self.uplink_delivered
    }

    /// This period without a downlink packet: the controller sends no plan (it knows it did
    /// not), so the actuator plays its buffer.
    pub fn skip_command(&mut self) {
        self.belief_before.clone_from(&self.belief);
        self.belief.receive(None);
        self.packet.clear();
        self.planned.clear();
        self.reference_len = 0;
    }

    /// Takes back this period's plan after [`PlantLoop::command`]: it was not sent (no slot),
    /// and the controller knows it.
    pub fn withdraw_command(&mut self) {
        self.belief.clone_from(&self.belief_before);
        self.belief.receive(None);
        self.packet.clear();
        self.reference_len = 0;
    }

    /// The actuator's side: this period's packet (when `delivered`) or its buffer, corrected
    /// by the tracker, applied to the plant for one period. Returns false when the plant left
    /// the finite numbers (the loop is over).
    pub fn actuate(&mut self, delivered: bool) -> Result<bool> {
        let plant = self.setup.plant;
        let down = delivered && !self.packet.is_empty();
        let buffered_before = self.side.actuator().buffered();
        let (sent_reference, sent_plan) = self.packet.split_at(self.reference_len);
        let mut applied = self.side.receive(down.then_some(sent_plan));
        // Settling: from the second period the plan is spent, the reference stays at its end.
        let hold = self.setup.cfg.after_plan == AfterPlan::Settle && self.spent && !down;
        if let Some(t) = &mut self.tracker {
            let r = (down && !sent_reference.is_empty()).then_some(sent_reference);
            applied = plant.saturate(t.apply_held(r, applied, &self.measured, hold)?);
        }
        self.spent = !down && !buffered_before;
        if !down && buffered_before {
            self.buffered_steps += 1;
        }
        // The plan sent is the last one; its buffer takes the next plan.
        core::mem::swap(&mut self.last_plan, &mut self.planned);
        self.last_down = down;
        self.applied.push(applied);
        if let Some(l) = &mut self.log {
            l.estimates.push(self.est.values());
            l.commanded.push(self.last_plan.first().copied().unwrap_or(f64::NAN));
            l.applied.push(applied);
            l.uplink.push(self.uplink_delivered);
            l.downlink.push(down);
            l.packets.push(self.packet.clone());
        }
        if !self.side.step(plant, applied) {
            return Ok(false);
        }
        self.states.push(*self.side.state());
        Ok(true)
    }

    /// The loop's record.
    pub fn finish(self) -> LoopRecord {
        LoopRecord {
            states: self.states,
            estimates: self.estimates,
            applied: self.applied,
            buffered_steps: self.buffered_steps,
            mpc_steps: self.mpc_steps,
            log: self.log,
        }
    }
}

/// The decoder's state for a latent given as f64 values.
fn decode_values(model: &Model, payload: &[f64]) -> Result<[f32; 4]> {
    let mut z = [0f32; MAX_D];
    let z = &mut z[..payload.len().min(MAX_D)];
    z.iter_mut().zip(payload).for_each(|(z, &v)| *z = v as f32);
    let mut xd = [0f32; 4];
    model.decode(z, &mut xd)?;
    Ok(xd)
}

/// What every episode of one controller on one system shares.
pub(crate) struct EpisodeContext<'a> {
    pub(crate) scenario: &'a Scenario,
    pub(crate) controller: Controller<'a>,
    pub(crate) link: &'a LinkParams,
    pub(crate) cfg: &'a ControlConfig,
    pub(crate) rf: &'a RuleFollower,
    /// The gain the decoded controllers apply and track with (the fitted model's, or the
    /// oracle's true one).
    pub(crate) lqr: Option<&'a Lqr>,
    pub(crate) x_star: State,
    /// What the sensor subtracts from the cart position (a goal in the relative frame).
    pub(crate) shift: f64,
}

/// One closed-loop episode as it happened.
pub(crate) struct EpisodeRun {
    /// The loop's record.
    pub(crate) record: LoopRecord,
    /// The same episode with the reference controller (true LQR, exact state, perfect link).
    pub(crate) ideal_states: Vec<State>,
    pub(crate) reference_score: f64,
    pub(crate) ledger: slk_channel::Ledger,
}

/// Episode `e` over the plant's own link: every period an uplink and a downlink slot.
pub(crate) fn run_episode(
    ctx: &EpisodeContext<'_>,
    mut mpc: Option<&mut Mpc>,
    e: u64,
    record: bool,
) -> Result<EpisodeRun> {
    let EpisodeContext { scenario, controller, link, cfg, rf, lqr, x_star, shift } = *ctx;
    let (x0, rng) = episode_start(scenario, cfg.seed, e);
    let ideal = rf.episode(x0, false, &mut rng.clone())?;
    let reference_score = scenario.score.score(&ideal.states, scenario.system.beta);
    let mut channel = episode_link(link, cfg.seed, scenario.system.id, e)?;
    let setup = LoopSetup { controller, cfg, plant: &rf.plant, lqr, x_star, shift };
    let mut lp = PlantLoop::new(setup, mpc.as_deref(), x0, rng, record)?;
    for _ in 0..scenario.steps {
        let up = channel.transmit(Direction::Uplink, lp.sense()?).delivered;
        lp.receive_uplink(up)?;
        let down = channel.transmit(Direction::Downlink, lp.command(mpc.as_deref_mut())?).delivered;
        if !lp.actuate(down)? {
            break;
        }
    }
    Ok(EpisodeRun {
        record: lp.finish(),
        ideal_states: ideal.states,
        reference_score,
        ledger: *channel.ledger(),
    })
}
