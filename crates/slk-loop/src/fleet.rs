//! Many plants on one shared cell (docs/fleet.md): every plant's [`PlantLoop`] run together,
//! period by period, its packets granted slots of the cell's uplink and downlink frames by one
//! scheduler. Payloads are the loops' own packets: the latent values (or the full state) at the
//! uplink's coding with the acknowledgement bit, and the plan's M inputs at the downlink's.

use serde::{Deserialize, Serialize};
use slk_channel::{Cell, CellParams, Direction, Policy, Quantization, Request, Scheduler};
use slk_core::mpc::Mpc;
use slk_sim::{Lqr, RuleFollower, Scenario};

use crate::control::{ControlConfig, Controller, controller_parts, episode_start};
use crate::episode::{LoopSetup, PlantLoop};
use crate::error::{Error, Result};

/// When the controller sends a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DownlinkPolicy {
    /// Only in a period whose uplink packet arrived (default): a plan from fresh news, whose
    /// start the plant side knows already (it sent it), so the packet carries the inputs alone.
    #[default]
    AfterUplink,
    /// Every period, led by the estimate the plan starts from (the private link's loop).
    EveryPeriod,
}

/// How the fleet's loops use the cell; every field has a documented default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FleetOptions {
    /// The cell (default [`CellParams::default`]).
    pub cell: CellParams,
    /// Who gets the slots (default oldest-first, measured best for d = 2; docs/decisions/fleet-defaults.md).
    pub policy: Policy,
    /// Coding of the uplink's values, the same for every loop (default 32-bit float, as the
    /// main experiment).
    pub uplink: Quantization,
    /// Bits per planned input on the downlink, uniform over the plant's ±u_max (default 8; 0
    /// codes inputs as the uplink codes its values).
    pub input_bits: u8,
    /// When the controller sends a plan (default after a delivered uplink).
    pub downlink: DownlinkPolicy,
    /// The model-driven policy's trigger: a plant asks to send when the correction its tracker
    /// would apply to the plan's prediction exceeds this force, N (default 1).
    pub trigger_n: f64,
    /// The model-driven policy asks for a plant not heard from for this many periods whatever
    /// its trigger (default 3, before a plan of M = 5 runs out).
    pub max_age: u64,
}

impl Default for FleetOptions {
    fn default() -> Self {
        FleetOptions {
            cell: CellParams::default(),
            policy: Policy::OldestFirst,
            uplink: Quantization::F32,
            input_bits: 8,
            downlink: DownlinkPolicy::AfterUplink,
            trigger_n: 1.0,
            max_age: 3,
        }
    }
}

impl FleetOptions {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        self.cell.validate()?;
        self.uplink.validate()?;
        let bad = |field, reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
        if self.input_bits > 32 {
            return bad("fleet.input_bits", "must be in 0..=32");
        }
        if !(self.trigger_n.is_finite() && self.trigger_n >= 0.0) {
            return bad("fleet.trigger_n", "must be finite and >= 0");
        }
        if !(1..=100_000).contains(&self.max_age) {
            return bad("fleet.max_age", "must be in 1..=100000");
        }
        Ok(())
    }
}

/// One plant of a fleet: its scenario, its controller, where it stands and how fast the
/// controller's trust in its prediction decays.
#[derive(Debug, Clone, Copy)]
pub struct FleetMember<'a> {
    /// The plant, its rule target and its score.
    pub scenario: &'a Scenario,
    /// The controller with the models it learned from the plant's data.
    pub controller: Controller<'a>,
    /// Distance to the base station, m.
    pub distance_m: f64,
    /// Seed of its episode (initial state and process noise).
    pub seed: u64,
    /// The controller's one-step prediction error on the plant's own data (scaled per state).
    pub error_rate: f64,
    /// How much that error grows per period without news (the spectral radius of the fitted
    /// model's A). The model-driven policy's uncertainty after `a` periods without news is
    /// `error_rate · (1 + g + … + g^a)`.
    pub growth: f64,
}

impl FleetMember<'_> {
    /// The controller's predicted error after `age` periods without news.
    pub fn uncertainty(&self, age: u64) -> f64 {
        let g = self.growth.clamp(0.0, 10.0);
        let n = age.min(1000) as i32 + 1;
        let sum = if (g - 1.0).abs() < 1e-9 { f64::from(n) } else { (g.powi(n) - 1.0) / (g - 1.0) };
        self.error_rate * sum
    }
}

/// What one plant of a fleet run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemberOutcome {
    /// Score of its episode, in [0, 1].
    pub score: f64,
    /// Score of the true-model LQR on the exact state over a perfect link, same episode.
    pub reference_score: f64,
    /// Mean SNR at its distance, dB.
    pub mean_snr_db: f64,
    /// Uplink packets granted a slot.
    pub uplink_granted: u64,
    /// Uplink packets delivered.
    pub uplink_delivered: u64,
    /// Uplink bits granted.
    pub uplink_bits: u64,
    /// Downlink packets granted a slot.
    pub downlink_granted: u64,
    /// Downlink packets delivered.
    pub downlink_delivered: u64,
    /// Downlink bits granted.
    pub downlink_bits: u64,
    /// Periods in which it asked to send (the model-driven trigger; every period otherwise).
    pub triggered: u64,
}

impl MemberOutcome {
    /// Whether it held its rule: a score of at least `share` of its own reference.
    pub fn held(&self, share: f64) -> bool {
        self.score >= share * self.reference_score
    }
}

/// Slots used and offered over a fleet run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FrameUse {
    /// Uplink slots granted.
    pub uplink_slots: u64,
    /// Downlink slots granted.
    pub downlink_slots: u64,
    /// Slots each direction offered (frames × slots).
    pub offered: u64,
}

/// A fleet run: every plant's outcome, in member order, and the frames' use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetOutcome {
    /// Per plant.
    pub members: Vec<MemberOutcome>,
    /// Slots used.
    pub frames: FrameUse,
}

/// What the fleet keeps of each plant beside its loop: its rule follower (the true plant) and
/// the LQR gain its controller tracks with. Built once by [`FleetPlants::new`]; a [`Fleet`]
/// borrows it.
#[derive(Debug)]
pub struct FleetPlants {
    rf: Vec<RuleFollower>,
    lqr: Vec<Option<Lqr>>,
    mpc: Vec<Option<Mpc>>,
}

impl FleetPlants {
    /// Every member's plant, MPC and gain for the loops of `cfg`.
    pub fn new(members: &[FleetMember<'_>], cfg: &ControlConfig) -> Result<Self> {
        cfg.validate()?;
        let (mut rf, mut lqr, mut mpc) = (Vec::new(), Vec::new(), Vec::new());
        for m in members {
            let r = m.scenario.rule_follower()?;
            let (mp, l) = controller_parts(m.scenario, &r, m.controller, cfg, m.scenario.setpoint())?;
            rf.push(r);
            lqr.push(l);
            mpc.push(mp);
        }
        Ok(FleetPlants { rf, lqr, mpc })
    }
}

/// Every plant's loop over one cell, one sampling period per [`Fleet::step`].
#[derive(Debug)]
pub struct Fleet<'a> {
    members: &'a [FleetMember<'a>],
    options: FleetOptions,
    cell: Cell,
    loops: Vec<PlantLoop<'a>>,
    mpcs: Vec<Option<Mpc>>,
    out: Vec<MemberOutcome>,
    up: Scheduler,
    down: Scheduler,
    alive: Vec<bool>,
    age: Vec<u64>,
    requests: Vec<Request>,
    grants: Vec<slk_channel::Grant>,
    delivered: Vec<bool>,
    got_up: Vec<bool>,
    got_down: Vec<bool>,
    granted: Vec<bool>,
    frames: FrameUse,
    /// Bits of a header, of one uplink value, of the acknowledgement, of one planned input.
    bits: [u64; 4],
    k: usize,
    steps: usize,
}

impl<'a> Fleet<'a> {
    /// The fleet of `members` (their plants built by [`FleetPlants::new`] with the same `cfg`,
    /// whose MPCs it takes) with `options`, every episode at its start; the cell's fading from
    /// `seed`.
    pub fn new(
        members: &'a [FleetMember<'a>],
        plants: &'a mut FleetPlants,
        options: &FleetOptions,
        cfg: &'a ControlConfig,
        seed: u64,
    ) -> Result<Self> {
        options.validate()?;
        cfg.validate()?;
        if plants.rf.len() != members.len() {
            return Err(Error::InvalidConfig {
                field: "fleet plants",
                reason: format!("built for {} members, given {}", plants.rf.len(), members.len()),
            });
        }
        let distances: Vec<f64> = members.iter().map(|m| m.distance_m).collect();
        let cell = Cell::new(options.cell, &distances, seed)?;
        let mpcs: Vec<Option<Mpc>> = plants.mpc.iter_mut().map(Option::take).collect();
        let plants: &'a FleetPlants = plants;
        let (mut loops, mut out) = (Vec::with_capacity(members.len()), Vec::with_capacity(members.len()));
        for (i, m) in members.iter().enumerate() {
            let rf = &plants.rf[i];
            let (x0, rng) = episode_start(m.scenario, m.seed, 0);
            let ideal = rf.episode(x0, false, &mut rng.clone())?;
            let setup = LoopSetup {
                controller: m.controller,
                cfg,
                plant: &rf.plant,
                lqr: plants.lqr[i].as_ref(),
                x_star: m.scenario.setpoint(),
                shift: 0.0,
            };
            let mut lp = PlantLoop::new(setup, mpcs[i].as_ref(), x0, rng, false)?;
            if options.input_bits > 0 {
                let u = rf.plant.u_max();
                lp.set_input_coding(Quantization::Uniform { bits: options.input_bits, lo: -u, hi: u });
            }
            loops.push(lp);
            out.push(MemberOutcome {
                score: 0.0,
                reference_score: m.scenario.score.score(&ideal.states, m.scenario.system.beta),
                mean_snr_db: cell.mean_snr_db(i),
                uplink_granted: 0,
                uplink_delivered: 0,
                uplink_bits: 0,
                downlink_granted: 0,
                downlink_delivered: 0,
                downlink_bits: 0,
                triggered: 0,
            });
        }
        let up_bits = u64::from(options.uplink.bits_per_value());
        let in_bits = if options.input_bits > 0 { u64::from(options.input_bits) } else { up_bits };
        let n = members.len();
        Ok(Fleet {
            members,
            options: *options,
            cell,
            loops,
            mpcs,
            out,
            up: Scheduler::new(options.policy),
            down: Scheduler::new(options.policy),
            alive: vec![true; n],
            age: vec![0; n],
            requests: Vec::new(),
            grants: Vec::new(),
            delivered: Vec::new(),
            got_up: vec![false; n],
            got_down: vec![false; n],
            granted: vec![false; n],
            frames: FrameUse::default(),
            bits: [u64::from(options.cell.header_bits), up_bits, u64::from(cfg.ack), in_bits],
            k: 0,
            steps: members.iter().map(|m| m.scenario.steps).max().unwrap_or(0),
        })
    }

    /// Whether every episode is over.
    pub fn done(&self) -> bool {
        self.k >= self.steps
    }

    /// Periods run so far.
    pub fn period(&self) -> usize {
        self.k
    }

    /// One sampling period of every live plant: the uplink frame, the controllers, the
    /// downlink frame, the actuators and the plants.
    pub fn step(&mut self) -> Result<()> {
        if self.done() {
            return Ok(());
        }
        self.uplink()?;
        self.downlink()?;
        for (i, lp) in self.loops.iter_mut().enumerate() {
            if self.alive[i] && !lp.actuate(self.got_down[i])? {
                self.alive[i] = false;
            }
        }
        self.frames.offered += self.options.cell.slots as u64;
        self.k += 1;
        Ok(())
    }

    /// The uplink frame: every live plant's packet, granted by the policy; the controllers'
    /// estimates.
    fn uplink(&mut self) -> Result<()> {
        let [header, up_bits, ack, _] = self.bits;
        let o = &self.options;
        self.requests.clear();
        for (i, lp) in self.loops.iter_mut().enumerate() {
            if !self.alive[i] || self.k >= self.members[i].scenario.steps {
                self.alive[i] = false;
                continue;
            }
            let payload = lp.sense()?;
            o.uplink.apply_all(payload);
            let bits = header + payload.len() as u64 * up_bits + ack;
            let triggered = o.policy != Policy::ModelDriven
                || self.age[i] + 1 >= o.max_age
                || lp.deviation()?.is_none_or(|d| d > o.trigger_n);
            self.out[i].triggered += u64::from(triggered);
            self.requests.push(request(&mut self.cell, &self.members[i], i, self.age[i], bits, triggered));
        }
        self.up.grant(&self.requests, o.cell.slots, &mut self.grants);
        self.cell.frame(Direction::Uplink, &self.grants, &mut self.delivered);
        self.got_up.iter_mut().for_each(|g| *g = false);
        for (g, &ok) in self.grants.iter().zip(&self.delivered) {
            let m = &mut self.out[g.plant];
            m.uplink_granted += 1;
            m.uplink_bits += g.bits;
            m.uplink_delivered += u64::from(ok);
            self.frames.uplink_slots += g.slots as u64;
            self.got_up[g.plant] = ok;
        }
        for (i, lp) in self.loops.iter_mut().enumerate() {
            if self.alive[i] {
                lp.receive_uplink(self.got_up[i])?;
                self.age[i] = if self.got_up[i] { 0 } else { self.age[i] + 1 };
            }
        }
        Ok(())
    }

    /// The downlink frame: plans for the plants the policy sends to, granted by the policy;
    /// a plan left without a slot is taken back.
    fn downlink(&mut self) -> Result<()> {
        let [header, up_bits, _, in_bits] = self.bits;
        let o = &self.options;
        self.requests.clear();
        for (i, lp) in self.loops.iter_mut().enumerate() {
            if !self.alive[i] {
                continue;
            }
            let sends = match o.downlink {
                DownlinkPolicy::AfterUplink => self.got_up[i],
                DownlinkPolicy::EveryPeriod => true,
            };
            if !sends {
                lp.skip_command();
                continue;
            }
            let total = lp.command(self.mpcs[i].as_mut())?.len();
            let reference = lp.reference_len();
            let plan = (total - reference) as u64;
            let bits = match o.downlink {
                DownlinkPolicy::AfterUplink => header + plan * in_bits,
                DownlinkPolicy::EveryPeriod => {
                    o.uplink.apply_all(&mut lp.packet_mut()[..reference]);
                    header + plan * in_bits + reference as u64 * up_bits
                }
            };
            self.requests.push(request(&mut self.cell, &self.members[i], i, self.age[i], bits, true));
        }
        self.down.grant(&self.requests, o.cell.slots, &mut self.grants);
        self.cell.frame(Direction::Downlink, &self.grants, &mut self.delivered);
        self.got_down.iter_mut().for_each(|g| *g = false);
        self.granted.iter_mut().for_each(|g| *g = false);
        for (g, &ok) in self.grants.iter().zip(&self.delivered) {
            let m = &mut self.out[g.plant];
            m.downlink_granted += 1;
            m.downlink_bits += g.bits;
            m.downlink_delivered += u64::from(ok);
            self.frames.downlink_slots += g.slots as u64;
            self.got_down[g.plant] = ok;
            self.granted[g.plant] = true;
        }
        for r in &self.requests {
            if !self.granted[r.plant] {
                self.loops[r.plant].withdraw_command();
            }
        }
        Ok(())
    }

    /// Every plant's outcome (scored on the periods run) and the frames' use.
    pub fn finish(self) -> FleetOutcome {
        let mut out = self.out;
        for ((o, lp), m) in out.iter_mut().zip(self.loops).zip(self.members) {
            let states = lp.finish().states;
            o.score = m.scenario.score.score(&states, m.scenario.system.beta);
        }
        FleetOutcome { members: out, frames: self.frames }
    }
}

/// Plant `i`'s request for a packet of `bits`, `age` periods after the controller last heard
/// from it.
fn request(
    cell: &mut Cell,
    member: &FleetMember<'_>,
    i: usize,
    age: u64,
    bits: u64,
    triggered: bool,
) -> Request {
    Request {
        plant: i,
        slots: cell.slots_for(i, bits),
        bits,
        age,
        triggered,
        uncertainty: member.uncertainty(age),
    }
}

/// Runs one episode of every member together over one cell with `options`, the loops set by
/// `cfg` (its packet length, acknowledgement and tracking); the cell's fading from `seed`.
pub fn run_fleet(
    members: &[FleetMember<'_>],
    options: &FleetOptions,
    cfg: &ControlConfig,
    seed: u64,
) -> Result<FleetOutcome> {
    let mut plants = FleetPlants::new(members, cfg)?;
    let mut fleet = Fleet::new(members, &mut plants, options, cfg, seed)?;
    while !fleet.done() {
        fleet.step()?;
    }
    Ok(fleet.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Dmdc;
    use slk_sim::{Dataset, DatasetConfig};

    fn floor_of(s: &Scenario) -> Dmdc {
        let data =
            Dataset::generate(s, &DatasetConfig { trajectories: 10, ..Default::default() }, 1).unwrap();
        Dmdc::fit(&data.train).unwrap()
    }

    fn run(slots: usize, policy: Policy, scenarios: &[Scenario], floors: &[Dmdc]) -> FleetOutcome {
        let members: Vec<FleetMember<'_>> = scenarios
            .iter()
            .zip(floors)
            .enumerate()
            .map(|(i, (s, f))| FleetMember {
                scenario: s,
                controller: Controller::DmdcMpc(f),
                distance_m: 50.0,
                seed: i as u64,
                error_rate: 0.1,
                growth: 1.0,
            })
            .collect();
        let options =
            FleetOptions { policy, cell: CellParams { slots, ..Default::default() }, ..Default::default() };
        run_fleet(&members, &options, &ControlConfig::default(), 3).unwrap()
    }

    #[test]
    fn a_roomy_cell_holds_every_plant_and_a_narrow_one_fewer() {
        let scenarios: Vec<Scenario> = (1..=5).map(|id| Scenario::paper(id).unwrap()).collect();
        let floors: Vec<Dmdc> = scenarios.iter().map(floor_of).collect();
        let roomy = run(200, Policy::RoundRobin, &scenarios, &floors);
        assert_eq!(roomy.members.len(), 5);
        for m in &roomy.members {
            assert!(m.held(0.9), "{m:?}");
            // Every period an uplink grant of 4 values at 32 bits and the ack bit.
            assert_eq!(m.uplink_granted, 251);
            assert_eq!(m.uplink_bits, 251 * 129);
            // A plan of 10 inputs at 8 bits after every delivered uplink.
            assert_eq!(m.downlink_bits, m.uplink_delivered * 80);
        }
        // Eight slots a frame serve one full-state packet a period: the five take turns.
        let narrow = run(8, Policy::RoundRobin, &scenarios, &floors);
        let granted: u64 = narrow.members.iter().map(|m| m.uplink_granted).sum();
        assert!(granted <= 251, "{granted}");
        let held = |o: &FleetOutcome| o.members.iter().filter(|m| m.held(0.9)).count();
        assert!(held(&narrow) < held(&roomy));
        // Deterministic.
        assert_eq!(run(8, Policy::RoundRobin, &scenarios, &floors), narrow);
    }

    #[test]
    fn bad_options_name_the_field() {
        let o = FleetOptions { trigger_n: f64::NAN, ..Default::default() };
        assert!(o.validate().unwrap_err().to_string().contains("fleet.trigger_n"));
        let o = FleetOptions { cell: CellParams { slots: 0, ..Default::default() }, ..Default::default() };
        assert!(o.validate().unwrap_err().to_string().contains("cell.slots"));
    }
}
