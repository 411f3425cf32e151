//! The fleet experiment (docs/fleet.md): a seeded family of plants around the paper's five on
//! one shared cell, each adapted from the reference model by phase 2 on its own data, and the
//! capacity curve: the share of plants that hold their rule against the fleet's size, for each
//! loop (d = 2, d = 4, the full-state floor) and scheduler.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use slk_channel::{LinkParams, Policy};
use slk_loop::{Controller, ControllerKind, Dmdc, FleetMember, FleetOptions, MemberOutcome, run_fleet};
use slk_model::train::{LinkedData, collect_over_link};
use slk_sim::{CartPoleParams, Dataset, DatasetConfig, Scenario, System};

use crate::config::Config;
use crate::error::{Error, Result};
use crate::experiment::grid::Unit;
use crate::experiment::pool::par_map;
use crate::experiment::unit::{UnitSetup, phase1_ranked, phase2, state_spread};

/// One loop the capacity curve compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetLoop {
    /// Latent values on the uplink (the proposed model's d); absent for the full-state floor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent_dim: Option<usize>,
    /// The controller (a learned one for a latent loop; `dmdc-mpc` for the floor).
    pub controller: ControllerKind,
}

impl FleetLoop {
    /// Its name in results, e.g. `d2 decoded-mpc` or `full-state dmdc-mpc`.
    pub fn name(&self) -> String {
        let c = serde_json::to_value(self.controller).ok().and_then(|v| v.as_str().map(str::to_string));
        let c = c.unwrap_or_default();
        match self.latent_dim {
            Some(d) => format!("d{d} {c}"),
            None => format!("full-state {c}"),
        }
    }
}

/// The family the fleet's plants are drawn from: plant i is the paper's system 1 + (i mod 5)
/// with its masses and pole length scaled, friction added, its target moved and its distance
/// drawn, each uniformly and from the fleet's seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Family {
    /// Masses and pole length are scaled by a factor log-uniform in [1/(1+s), 1+s] (default 0.25).
    pub scale: f64,
    /// The target β moves by up to this, m (default 0.5).
    pub beta_jitter_m: f64,
    /// Cart friction up to this, N·s/m (default 0.5).
    pub cart_friction_max: f64,
    /// Pivot friction up to this, N·m·s/rad (default 0.01).
    pub pivot_friction_max: f64,
    /// Distances are the cell's reference distance times 10^u, u uniform in [−w, w]
    /// (default 0.15: mean SNRs within ±4.5 dB of the cell's at η = 3, median the cell's).
    pub distance_spread_decades: f64,
}

impl Default for Family {
    fn default() -> Self {
        Family {
            scale: 0.25,
            beta_jitter_m: 0.5,
            cart_friction_max: 0.5,
            pivot_friction_max: 0.01,
            distance_spread_decades: 0.15,
        }
    }
}

/// Settings of the fleet experiment (`slk-train fleet`); every field has a documented default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FleetConfig {
    /// Fleet sizes N of the capacity curve (default 8 to 96, every 4 up to 32); the plants of a smaller fleet are
    /// the first of the larger one.
    pub sizes: Vec<usize>,
    /// Seeds (default 0 and 1): each draws its own family, data, models and fading.
    pub seeds: Vec<u64>,
    /// Schedulers compared (default all three).
    pub policies: Vec<Policy>,
    /// Loops compared (default d = 2 and d = 4 with decoded MPC, and the full-state floor).
    pub loops: Vec<FleetLoop>,
    /// L5 weight of the models (default 10, where d = 2 controls).
    pub goal: f64,
    /// A plant holds when its score is at least this share of its own reference (default 0.9).
    pub held_share: f64,
    /// The plant family.
    pub family: Family,
    /// Phase-2 trajectories each plant collects and sends (default 20; the main experiment's
    /// `adapt_fraction` gives 10, where d = 2 holds fewer of the family's plants).
    pub adapt_trajectories: usize,
    /// Planned inputs per downlink packet, M, in the fleet's loops (default 5; the main
    /// experiment's `control.packet_inputs` is for a private link).
    pub packet_inputs: usize,
    /// What the plant-side tracker does once a plan is spent, in the fleet's loops (default
    /// settle on its end: measured in docs/decisions/fleet-defaults.md; the main experiment's
    /// `control.after_plan` is for a private link).
    pub after_plan: slk_loop::AfterPlan,
    /// The cell and how the loops use it (the scheduler comes from `policies`).
    pub options: FleetOptions,
}

impl Default for FleetConfig {
    fn default() -> Self {
        FleetConfig {
            sizes: vec![8, 12, 16, 20, 24, 28, 32, 40, 48, 64, 80, 96],
            seeds: vec![0, 1],
            policies: Policy::ALL.to_vec(),
            loops: vec![
                FleetLoop { latent_dim: Some(2), controller: ControllerKind::DecodedMpc },
                FleetLoop { latent_dim: Some(4), controller: ControllerKind::DecodedMpc },
                FleetLoop { latent_dim: None, controller: ControllerKind::DmdcMpc },
            ],
            goal: 10.0,
            held_share: 0.9,
            family: Family::default(),
            adapt_trajectories: 20,
            packet_inputs: 5,
            after_plan: slk_loop::AfterPlan::Settle,
            options: FleetOptions::default(),
        }
    }
}

impl FleetConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
        if self.sizes.is_empty() || self.sizes.iter().any(|&n| !(1..=100_000).contains(&n)) {
            return bad("fleet.sizes", "must be non-empty, each in 1..=100000");
        }
        if self.seeds.is_empty() {
            return bad("fleet.seeds", "must be non-empty");
        }
        if self.policies.is_empty() {
            return bad("fleet.policies", "must be non-empty");
        }
        if self.loops.is_empty() {
            return bad("fleet.loops", "must be non-empty");
        }
        for l in &self.loops {
            match (l.latent_dim, l.controller) {
                (None, ControllerKind::DmdcMpc) => {}
                (Some(d), c)
                    if (1..=slk_core::layout::MAX_D).contains(&d) && ControllerKind::LEARNED.contains(&c) => {
                }
                _ => {
                    return bad(
                        "fleet.loops",
                        "each loop is a latent_dim in 1..=16 with a learned controller (latent-mpc, decoded-mpc, decoded-lqr), or the floor (controller dmdc-mpc, no latent_dim)",
                    );
                }
            }
        }
        if !(self.goal.is_finite() && self.goal >= 0.0) {
            return bad("fleet.goal", "must be finite and >= 0");
        }
        if !(self.held_share.is_finite() && self.held_share > 0.0 && self.held_share <= 1.0) {
            return bad("fleet.held_share", "must be in (0, 1]");
        }
        let f = &self.family;
        for (field, v, hi) in [
            ("fleet.family.scale", f.scale, 1.0),
            ("fleet.family.beta_jitter_m", f.beta_jitter_m, 5.0),
            ("fleet.family.cart_friction_max", f.cart_friction_max, 10.0),
            ("fleet.family.pivot_friction_max", f.pivot_friction_max, 1.0),
            ("fleet.family.distance_spread_decades", f.distance_spread_decades, 2.0),
        ] {
            if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                return Err(Error::InvalidConfig { field, reason: format!("must be in [0, {hi}], is {v}") });
            }
        }
        if !(3..=100_000).contains(&self.adapt_trajectories) {
            return bad("fleet.adapt_trajectories", "must be in 3..=100000");
        }
        if !(1..=200).contains(&self.packet_inputs) {
            return bad("fleet.packet_inputs", "must be in 1..=200");
        }
        self.options.validate()?;
        Ok(())
    }

    /// The largest fleet.
    pub fn max_size(&self) -> usize {
        self.sizes.iter().copied().max().unwrap_or(0)
    }
}

/// One plant of the family as drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetPlant {
    /// The paper system it was drawn around (0 for a `[[plants]]` entry of the config).
    pub around: u8,
    /// The `[[plants]]` entry of the config it is, if one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config_plant: Option<usize>,
    /// Pole mass, cart mass, pole length (kg, kg, m).
    pub masses_length: [f64; 3],
    /// Cart and pivot friction.
    pub friction: [f64; 2],
    /// Its target β, m.
    pub beta: f64,
    /// Distance to the base station, m.
    pub distance_m: f64,
    /// Its mean SNR there, dB.
    pub mean_snr_db: f64,
    /// Bits its phase-2 data took on the uplink.
    pub adapt_bits: u64,
}

/// One fleet run: a size, a scheduler, a loop, a seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetRun {
    /// Fleet size N.
    pub size: usize,
    /// Scheduler.
    pub policy: Policy,
    /// The loop.
    pub fleet_loop: FleetLoop,
    /// Whether the cell had room for every packet (the loop's ceiling).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub roomy: bool,
    /// Seed.
    pub seed: u64,
    /// Plants that held their rule.
    pub held: usize,
    /// Uplink and downlink slots granted, and the slots each direction offered.
    pub slots: [u64; 3],
    /// Every plant.
    pub members: Vec<MemberOutcome>,
}

/// The fleet experiment's results: its config, the plants of each seed, every run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetResult {
    /// Version of this layout.
    pub schema: u32,
    /// The settings it ran with.
    pub config: FleetConfig,
    /// The loops' settings (packet length, acknowledgement, tracking, MPC weights).
    pub control: slk_loop::ControlConfig,
    /// The plants of each seed, in fleet order.
    pub plants: Vec<(u64, Vec<FleetPlant>)>,
    /// Every run, by seed, size, scheduler and loop.
    pub runs: Vec<FleetRun>,
}

/// Layout version of [`FleetResult`].
pub const FLEET_SCHEMA: u32 = 1;

/// Where the fleet run spent its time (not part of the results: the bits do not depend on it).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FleetTimings {
    /// Phase 1 on the reference, per seed and loop depth, s.
    pub phase1_s: f64,
    /// Phase 2 of every plant (its data, the fits), wall clock, s.
    pub adapt_s: f64,
    /// Plants adapted.
    pub adapted: usize,
    /// The fleet runs, wall clock, s.
    pub runs_s: f64,
}

/// A seeded 64-bit key of plant `i` of seed `seed`.
fn plant_seed(seed: u64, i: usize) -> u64 {
    let mut z = seed ^ 0x5eed_f1ee_7000_0000 ^ ((i as u64) << 1);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The first `n` plants of seed `seed`: the config's `[[plants]]` (at the cell's reference
/// distance), then the family.
pub fn family(cfg: &Config, fleet: &FleetConfig, seed: u64, n: usize) -> Result<Vec<(Scenario, FleetPlant)>> {
    let mut out = Vec::with_capacity(n);
    let cell = &fleet.options.cell;
    for (i, p) in cfg.plants.iter().enumerate().take(n) {
        let s = p.scenario(i, crate::config::PLANT_ID_BASE + i as u8)?;
        let mut s = s;
        s.system.id = 0;
        let mut info = plant_of(&s, 0, cell.reference_distance_m, cell);
        info.config_plant = Some(i);
        out.push((s, info));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(plant_seed(seed, usize::MAX >> 1));
    let f = &fleet.family;
    let mut i = 0usize;
    while out.len() < n {
        let around = (i % 5) as u8 + 1;
        i += 1;
        let base = System::paper(around)?;
        let ln = (1.0 + f.scale).ln();
        let mut factor = || (rng.random_range(-1.0..=1.0) * ln).exp();
        let (m, mc, l) = (
            base.params.pole_mass() * factor(),
            base.params.cart_mass() * factor(),
            base.params.length() * factor(),
        );
        let cf = rng.random_range(0.0..=1.0) * f.cart_friction_max;
        let pf = rng.random_range(0.0..=1.0) * f.pivot_friction_max;
        let beta = base.beta + rng.random_range(-1.0..=1.0) * f.beta_jitter_m;
        let distance =
            cell.reference_distance_m * 10f64.powf(rng.random_range(-1.0..=1.0) * f.distance_spread_decades);
        let params = CartPoleParams::new(m, mc, l)?.with_friction(cf, pf)?;
        let s = Scenario::new(System { id: 0, params, beta });
        s.validate()?;
        out.push((s, plant_of(&s, around, distance, cell)));
    }
    Ok(out)
}

fn plant_of(s: &Scenario, around: u8, distance_m: f64, cell: &slk_channel::CellParams) -> FleetPlant {
    let p = &s.system.params;
    FleetPlant {
        around,
        config_plant: None,
        masses_length: [p.pole_mass(), p.cart_mass(), p.length()],
        friction: [p.cart_friction(), p.pivot_friction()],
        beta: s.system.beta,
        distance_m,
        mean_snr_db: 10.0 * cell.mean_snr_at(distance_m).log10(),
        adapt_bits: 0,
    }
}

/// What one plant learned from its own data, for every latent depth of the loops.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptedPlant {
    /// Phase 2's fits, one per latent depth.
    pub fits: Vec<LatentFit>,
    /// The full-state model fitted on its data (the decoded controllers' and the floor's).
    pub plant: Dmdc,
    /// One-step prediction error of `plant` on its data (the model-driven scheduler's
    /// uncertainty).
    pub error_rate: f64,
}

/// Phase 2's fit of one plant at one latent depth, as `.slk` bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatentFit {
    /// Latent dimension d.
    pub d: usize,
    /// The fit the latent MPC keeps.
    pub latent: Vec<u8>,
    /// The fit the decoded controllers keep, when it is another restart's.
    pub decoded: Option<Vec<u8>>,
}

/// One seed's fleet, adapted: the plants as drawn and what each learned. A fleet run of any
/// size, scheduler and loop of that seed needs only this ([`run_fleet_job`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptedFleet {
    /// The seed.
    pub seed: u64,
    /// The plants, in fleet order.
    pub plants: Vec<FleetPlant>,
    /// What each learned, in the same order.
    pub adapted: Vec<AdaptedPlant>,
}

/// One fleet run to do: a size, a scheduler, a loop (of one seed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FleetJob {
    /// Fleet size N.
    pub size: usize,
    /// Scheduler.
    pub policy: Policy,
    /// The loop.
    pub fleet_loop: FleetLoop,
    /// A cell with room for every packet of every plant (the loop's ceiling: what its models
    /// hold without congestion).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub roomy: bool,
}

/// Every run of one seed, in report order: each loop's ceiling (the largest fleet in a cell
/// with room for everyone, the first scheduler), then size, scheduler, loop.
pub fn fleet_jobs(fleet: &FleetConfig) -> Vec<FleetJob> {
    let mut jobs = Vec::new();
    for &fleet_loop in &fleet.loops {
        let policy = fleet.policies[0];
        jobs.push(FleetJob { size: fleet.max_size(), policy, fleet_loop, roomy: true });
    }
    for &size in &fleet.sizes {
        for &policy in &fleet.policies {
            for &fleet_loop in &fleet.loops {
                jobs.push(FleetJob { size, policy, fleet_loop, roomy: false });
            }
        }
    }
    jobs
}

/// Slots per frame of the roomy cell: a frame's worth for every plant.
fn roomy_slots(fleet: &FleetConfig, size: usize) -> usize {
    fleet.options.cell.slots.saturating_mul(size).min(1_000_000)
}

/// The latent depths the loops need.
fn depths(fleet: &FleetConfig) -> Vec<usize> {
    let mut d: Vec<usize> = fleet.loops.iter().filter_map(|l| l.latent_dim).collect();
    d.sort_unstable();
    d.dedup();
    d
}

/// Draws seed `seed`'s family and adapts every plant: phase 1 on the reference (every latent
/// depth, its data over a link at the cell's mean SNR), then phase 2 on each plant's own data
/// over a link at its mean SNR, on `threads` workers (0: one per core). Returns the fleet and
/// the seconds phase 1 and phase 2 took.
pub fn adapt_fleet(cfg: &Config, seed: u64, threads: usize) -> Result<(AdaptedFleet, [f64; 2])> {
    cfg.validate()?;
    let fleet = &cfg.fleet;
    fleet.validate()?;
    let snr_db = fleet.options.cell.mean_snr_db;
    let t0 = Instant::now();
    let reference = cfg.scenario(cfg.reference)?;
    let full_cfg = DatasetConfig { trajectories: cfg.trajectories_of(cfg.reference), ..Default::default() };
    let ref_data = Dataset::generate(&reference, &full_cfg, seed)?;
    let ref_data = collect_over_link(&ref_data, &LinkParams::with_snr_db(snr_db), 0)?;
    let mut phase1 = Vec::new();
    for d in depths(fleet) {
        let unit = Unit { latent_dim: d, snr_db, seed, goal: fleet.goal };
        let setup = UnitSetup::new(cfg, &unit);
        let restarts = phase1_ranked(&setup, &reference, &ref_data.dataset)?;
        phase1.push((d, setup, restarts));
    }
    let phase1_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let drawn = family(cfg, fleet, seed, fleet.max_size())?;
    let small_cfg = DatasetConfig { trajectories: fleet.adapt_trajectories, ..Default::default() };
    let jobs: Vec<usize> = (0..drawn.len()).collect();
    let adapted: Vec<(AdaptedPlant, u64)> = par_map(threads, &jobs, |&i| {
        let (scenario, info) = &drawn[i];
        let data = Dataset::generate(scenario, &small_cfg, plant_seed(seed, i))?;
        let data = collect_over_link(&data, &LinkParams::with_snr_db(info.mean_snr_db), 1)?;
        let plant = Dmdc::fit(&data.dataset.train)?;
        let mut fits = Vec::new();
        for (d, setup, restarts) in &phase1 {
            let (o, decoded) = phase2(setup, scenario, restarts, &data, &setup.lsk)?;
            let decoded = decoded.map(|o| o.model);
            fits.push(LatentFit {
                d: *d,
                latent: o.model.to_bytes(),
                decoded: decoded.map(|m| m.to_bytes()),
            });
        }
        let error_rate = one_step_error(&plant, &data);
        Ok((AdaptedPlant { fits, plant, error_rate }, data.ledger.uplink.bits_attempted))
    })?;
    let mut plants: Vec<FleetPlant> = drawn.into_iter().map(|(_, p)| p).collect();
    for (p, (_, bits)) in plants.iter_mut().zip(&adapted) {
        p.adapt_bits = *bits;
    }
    let adapted = adapted.into_iter().map(|(a, _)| a).collect();
    Ok((AdaptedFleet { seed, plants, adapted }, [phase1_s, t0.elapsed().as_secs_f64()]))
}

/// The scenario of a drawn plant (what [`family`] built it from).
fn scenario_of(cfg: &Config, p: &FleetPlant) -> Result<Scenario> {
    if let Some(i) = p.config_plant {
        let spec = cfg.plants.get(i).ok_or(Error::InvalidConfig {
            field: "plants",
            reason: format!("the fleet's plant {i} is not in this config"),
        })?;
        let mut s = spec.scenario(i, crate::config::PLANT_ID_BASE + i as u8)?;
        s.system.id = 0;
        return Ok(s);
    }
    let [m, mc, l] = p.masses_length;
    let params = CartPoleParams::new(m, mc, l)?.with_friction(p.friction[0], p.friction[1])?;
    let s = Scenario::new(System { id: 0, params, beta: p.beta });
    s.validate()?;
    Ok(s)
}

/// One fleet run of `job` on `adapted`'s first `job.size` plants.
pub fn run_fleet_job(cfg: &Config, adapted: &AdaptedFleet, job: &FleetJob) -> Result<FleetRun> {
    let fleet = &cfg.fleet;
    let n = job.size;
    if n > adapted.plants.len() || adapted.adapted.len() != adapted.plants.len() {
        return Err(Error::InvalidConfig {
            field: "fleet.sizes",
            reason: format!("a fleet of {n} from {} adapted plants", adapted.plants.len()),
        });
    }
    let scenarios: Vec<Scenario> =
        adapted.plants[..n].iter().map(|p| scenario_of(cfg, p)).collect::<Result<_>>()?;
    let d = job.fleet_loop.latent_dim;
    let models: Vec<Option<(slk_core::Model, slk_core::Model)>> = adapted.adapted[..n]
        .iter()
        .map(|a| {
            let Some(d) = d else { return Ok(None) };
            let fit = a.fits.iter().find(|f| f.d == d).ok_or(Error::InvalidConfig {
                field: "fleet.loops",
                reason: format!("no phase-2 fit at d = {d}"),
            })?;
            let latent = slk_core::Model::from_bytes(&fit.latent)?;
            let decoded = match &fit.decoded {
                Some(b) => slk_core::Model::from_bytes(b)?,
                None => latent.clone(),
            };
            Ok(Some((latent, decoded)))
        })
        .collect::<Result<_>>()?;
    let members: Vec<FleetMember<'_>> = (0..n)
        .map(|i| {
            let a = &adapted.adapted[i];
            let controller = match (&models[i], job.fleet_loop.controller) {
                (Some((latent, _)), ControllerKind::LatentMpc) => Controller::LatentMpc(latent),
                (Some((_, decoded)), ControllerKind::DecodedLqr) => {
                    Controller::DecodedLqr { model: decoded, plant: &a.plant }
                }
                (Some((_, decoded)), _) => Controller::DecodedMpc { model: decoded, plant: &a.plant },
                (None, _) => Controller::DmdcMpc(&a.plant),
            };
            FleetMember {
                scenario: &scenarios[i],
                controller,
                distance_m: adapted.plants[i].distance_m,
                seed: plant_seed(adapted.seed, i),
                error_rate: a.error_rate,
                growth: a.plant.spectral_radius(),
            }
        })
        .collect();
    let mut options = FleetOptions { policy: job.policy, ..fleet.options };
    if job.roomy {
        options.cell.slots = roomy_slots(fleet, n);
    }
    let control = fleet_control(cfg, adapted.seed);
    let out = run_fleet(&members, &options, &control, adapted.seed)?;
    Ok(FleetRun {
        size: n,
        policy: job.policy,
        fleet_loop: job.fleet_loop,
        roomy: job.roomy,
        seed: adapted.seed,
        held: out.members.iter().filter(|m| m.held(fleet.held_share)).count(),
        slots: [out.frames.uplink_slots, out.frames.downlink_slots, out.frames.offered],
        members: out.members,
    })
}

/// The loops' settings of a fleet run: the config's, with the fleet's plan length, what the
/// tracker does after a plan, and `seed`.
fn fleet_control(cfg: &Config, seed: u64) -> slk_loop::ControlConfig {
    slk_loop::ControlConfig {
        seed,
        packet_inputs: cfg.fleet.packet_inputs,
        after_plan: cfg.fleet.after_plan,
        ..cfg.control
    }
}

/// The results of every seed's fleet and runs, in config order whatever order they came in.
pub fn assemble_fleet(
    cfg: &Config,
    mut seeds: Vec<(u64, Vec<FleetPlant>)>,
    mut runs: Vec<FleetRun>,
) -> FleetResult {
    let fleet = &cfg.fleet;
    let seed_pos = |s: u64| fleet.seeds.iter().position(|&x| x == s).unwrap_or(usize::MAX);
    seeds.sort_by_key(|(s, _)| seed_pos(*s));
    let jobs = fleet_jobs(fleet);
    let job_pos = |r: &FleetRun| {
        jobs.iter()
            .position(|j| {
                j.size == r.size && j.policy == r.policy && j.fleet_loop == r.fleet_loop && j.roomy == r.roomy
            })
            .unwrap_or(usize::MAX)
    };
    runs.sort_by_key(|r| (seed_pos(r.seed), job_pos(r)));
    FleetResult {
        schema: FLEET_SCHEMA,
        config: fleet.clone(),
        control: fleet_control(cfg, 0),
        plants: seeds,
        runs,
    }
}

/// The median one-step error of `plant` on `data`'s training split, each state scaled by its
/// spread there.
fn one_step_error(plant: &Dmdc, data: &LinkedData) -> f64 {
    let scale = &state_spread(&data.dataset.train);
    let mut e: Vec<f64> = data
        .dataset
        .train
        .iter()
        .flat_map(|t| {
            (0..t.inputs.len()).map(move |k| {
                let p = plant.predict(&t.states[k], &t.inputs[k..=k]);
                (0..4).map(|i| ((p[i] - t.states[k + 1][i]) / scale[i]).powi(2)).sum::<f64>().sqrt()
            })
        })
        .filter(|v| v.is_finite())
        .collect();
    if e.is_empty() {
        return 1.0;
    }
    e.sort_by(f64::total_cmp);
    e[e.len() / 2]
}

/// Runs the fleet experiment of `cfg.fleet` (the models trained with `cfg`'s settings) on
/// `threads` workers (0: one per core); returns the results and where the time went.
pub fn run_fleet_experiment(cfg: &Config, threads: usize) -> Result<(FleetResult, FleetTimings)> {
    let mut timings = FleetTimings::default();
    let (mut plants, mut runs) = (Vec::new(), Vec::new());
    for &seed in &cfg.fleet.seeds {
        let (adapted, [p1, p2]) = adapt_fleet(cfg, seed, threads)?;
        timings.phase1_s += p1;
        timings.adapt_s += p2;
        timings.adapted += adapted.plants.len();
        let t0 = Instant::now();
        runs.append(&mut par_map(threads, &fleet_jobs(&cfg.fleet), |job| run_fleet_job(cfg, &adapted, job))?);
        timings.runs_s += t0.elapsed().as_secs_f64();
        plants.push((seed, adapted.plants));
    }
    Ok((assemble_fleet(cfg, plants, runs), timings))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_family_is_seeded_nested_and_around_the_paper() {
        let cfg = Config::default();
        let fleet = FleetConfig::default();
        let a = family(&cfg, &fleet, 3, 12).unwrap();
        let b = family(&cfg, &fleet, 3, 20).unwrap();
        assert_eq!(
            a.iter().map(|p| &p.1).collect::<Vec<_>>(),
            b[..12].iter().map(|p| &p.1).collect::<Vec<_>>()
        );
        assert_ne!(family(&cfg, &fleet, 4, 12).unwrap()[0].1, a[0].1);
        for (s, p) in &b {
            let base = System::paper(p.around).unwrap();
            let r = s.system.params.length() / base.params.length();
            assert!((0.8 - 1e-9..=1.25 + 1e-9).contains(&r), "{r}");
            assert!((s.system.beta - base.beta).abs() <= 0.5);
            assert!((p.mean_snr_db - 15.0).abs() <= 4.5 + 1e-9, "{}", p.mean_snr_db);
        }
    }

    #[test]
    fn a_floor_with_a_latent_dim_is_refused() {
        let mut f = FleetConfig::default();
        f.loops.push(FleetLoop { latent_dim: Some(2), controller: ControllerKind::DmdcMpc });
        assert!(f.validate().unwrap_err().to_string().contains("fleet.loops"));
        let f = FleetConfig { sizes: vec![], ..FleetConfig::default() };
        assert!(f.validate().unwrap_err().to_string().contains("fleet.sizes"));
    }
}
