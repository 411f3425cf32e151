//! One unit of the paper's experiment (docs/link.md, §4–§6), the pipeline: every system's data
//! received over the link, phase 1 on the reference, phase 2 and the baselines on every
//! system, the NRMSE against the floors, the uplink samples, and the closed loops with every
//! controller. Units are independent and seeded, so they run on any number of threads with the
//! same bits (the grid is in `grid.rs`, the result schema in `schema.rs`, the run folder in
//! `store.rs`).

use std::path::Path;
use std::time::Instant;

use slk_channel::LinkParams;
use slk_sim::{Dataset, DatasetConfig, Scenario, Trajectory};

use crate::config::Config;
use crate::error::{Error, Result};
use crate::experiment::grid::{Method, Unit};
use crate::experiment::schema::{
    ControlCell, LossCurve, MovedGoal, NrmseCell, Samples, SystemResult, UnitResult,
};
use crate::experiment::shared::{Floor, RunCache};
use crate::output::{create_dir, write_atomic};
use slk_loop::{ControlSummary, Controller, GoalFrame, linear_check, run_control_goal, run_control_recorded};
use slk_loop::{Dmdc, latent_predict, nrmse, state_range};
use slk_model::LossWeights;
use slk_model::train::{DskConfig, DskOutcome, LatentRule, train_dsk, train_individual_linked, train_shared};
use slk_model::train::{LinkedData, collect_over_link};
use slk_model::train::{LskConfig, Normalisation, rule_robustness, train_lsk_linked};

#[derive(Debug)]
pub(super) struct SystemData {
    scenario: Scenario,
    /// This system's link (the grid's SNR; a plant may bring its own parameters).
    link: LinkParams,
    /// All trajectories, sent over the link (train + validation); test kept clean.
    full: LinkedData,
    /// The phase-2 share (train + validation over the link), when not the reference.
    small: Option<LinkedData>,
    test: Vec<Trajectory>,
}

/// A learned method's model on one system, with what it cost and how it trained.
struct Trained {
    method: Method,
    model: slk_core::Model,
    /// The fit the decoded controllers use, where phase 2 chose another than `model`.
    decoded: Option<slk_core::Model>,
    /// The full-state linear model fitted from the data the method trained on (the decoded
    /// controllers plan with it).
    plant: Dmdc,
    samples: Samples,
    epochs: usize,
    curve: LossCurve,
}

/// Stage timer of a unit.
struct Stages {
    mark: Instant,
    seconds: Vec<(String, f64)>,
}

impl Stages {
    fn lap(&mut self, name: &str) {
        let now = Instant::now();
        let dt = (now - self.mark).as_secs_f64();
        self.mark = now;
        match self.seconds.iter_mut().find(|s| s.0 == name) {
            Some(s) => s.1 += dt,
            None => self.seconds.push((name.to_string(), dt)),
        }
    }
}

fn ledger_of(l: &LinkedData) -> Samples {
    Samples {
        attempted: l.ledger.uplink.packets_attempted,
        delivered: l.ledger.uplink.packets_delivered,
        bits: l.ledger.uplink.bits_attempted,
    }
}

/// The normalisation reading the report adds beside the config's, and its method.
fn other_reading(n: Normalisation) -> (Normalisation, Method) {
    match n {
        Normalisation::Reference => (Normalisation::PerSystem, Method::ProposedPerSystem),
        Normalisation::PerSystem => (Normalisation::Reference, Method::ProposedReference),
    }
}

/// The settings one unit trains and controls with (the grid's d, seed and L5 weight applied).
/// A unit's settings of every stage (the grid's values laid over the config's).
pub(super) struct UnitSetup {
    pub(super) dsk: DskConfig,
    pub(super) lsk: LskConfig,
    pub(super) control: slk_loop::ControlConfig,
}

impl UnitSetup {
    pub(super) fn new(cfg: &Config, unit: &Unit) -> Self {
        let weights = LossWeights { goal: unit.goal, ..cfg.dsk.weights };
        UnitSetup {
            dsk: DskConfig { latent_dim: unit.latent_dim, seed: unit.seed, weights, ..cfg.dsk },
            lsk: LskConfig {
                seed: unit.seed,
                weights: LossWeights { goal: unit.goal, ..cfg.lsk.weights },
                ..cfg.lsk
            },
            control: slk_loop::ControlConfig { seed: unit.seed, ..cfg.control },
        }
    }

    /// The closed-loop settings to run: the config's, then without plant-side tracking, then
    /// without packetised control either (the loop of one input per packet), each only when it
    /// differs from the ones before (so the report shows every mechanism's share).
    fn control_variants(&self) -> Vec<slk_loop::ControlConfig> {
        control_variants(&self.control)
    }
}

/// The closed-loop settings a unit runs for the loop `control`: it, then without plant-side
/// tracking, then without packetised control either, each only when it differs from the ones
/// before.
pub(crate) fn control_variants(control: &slk_loop::ControlConfig) -> Vec<slk_loop::ControlConfig> {
    let untracked = slk_loop::ControlConfig { tracking: false, ..*control };
    let plain = slk_loop::ControlConfig { packet_inputs: 1, ack: false, ..untracked };
    let mut out = vec![*control];
    for v in [untracked, plain] {
        if !out.contains(&v) {
            out.push(v);
        }
    }
    out
}

/// Every system's data of a unit: all trajectories over the link, the phase-2 share of the
/// target systems over the link, and the clean test split.
fn collect_data(cfg: &Config, unit: &Unit) -> Result<Vec<SystemData>> {
    let mut data = Vec::new();
    for id in cfg.system_ids() {
        let scenario = cfg.scenario(id)?;
        let link = &cfg.link_of(id, unit.snr_db);
        let trajectories = cfg.trajectories_of(id);
        let full_cfg = DatasetConfig { trajectories, ..Default::default() };
        let small = ((cfg.adapt_fraction * trajectories as f64).round() as usize).max(3);
        let small_cfg = DatasetConfig { trajectories: small, ..Default::default() };
        let full = Dataset::generate(&scenario, &full_cfg, unit.seed)?;
        let test = full.test.clone();
        let small = if id == cfg.reference {
            None
        } else {
            // The first trajectories of the same recipe; its own test split is not used.
            let s = Dataset::generate(&scenario, &small_cfg, unit.seed)?;
            Some(collect_over_link(&s, link, 1)?)
        };
        let full = collect_over_link(&full, link, 0)?;
        data.push(SystemData { scenario, link: *link, full, small, test });
    }
    Ok(data)
}

/// Every learned method on one system, once, in report order; the mined rule of the proposed
/// model. Every table of the unit is mapped from this list.
fn train_system(
    cfg: &Config,
    setup: &UnitSetup,
    sd: &SystemData,
    restarts: &[DskOutcome],
    shared: Option<&DskOutcome>,
    stages: &mut Stages,
) -> Result<(Vec<Trained>, Option<LatentRule>)> {
    let trained = |method, o: &DskOutcome, data: &LinkedData| -> Result<Trained> {
        Ok(Trained {
            method,
            model: o.model.clone(),
            decoded: None,
            plant: Dmdc::fit(&data.dataset.train)?,
            samples: ledger_of(data),
            epochs: o.best_epoch + 1,
            curve: LossCurve::of(&o.history),
        })
    };
    let mut learned = Vec::new();
    let mut rule = None;
    let (other_norm, other_method) = other_reading(cfg.lsk.normalisation);
    match &sd.small {
        // On the reference system both readings are the phase-1 model.
        None => {
            for m in [Method::Proposed, other_method] {
                learned.push(trained(m, &restarts[0], &sd.full)?);
            }
        }
        Some(small) => {
            for (method, normalisation) in
                [(Method::Proposed, cfg.lsk.normalisation), (other_method, other_norm)]
            {
                let lsk = LskConfig { normalisation, ..setup.lsk };
                let (o, decoded) = phase2(setup, &sd.scenario, restarts, small, &lsk)?;
                if method == Method::Proposed {
                    rule = o.rule.clone();
                }
                learned.push(Trained {
                    method,
                    model: o.model,
                    decoded: decoded.map(|d| d.model),
                    plant: Dmdc::fit(&small.dataset.train)?,
                    samples: ledger_of(small),
                    epochs: o.best_epoch + 1,
                    curve: LossCurve::of(&o.history),
                });
            }
        }
    }
    stages.lap("phase 2");
    let (individual, _) = train_individual_linked(&setup.dsk, &setup.lsk, &sd.full)?;
    learned.push(trained(Method::Individual, &individual, &sd.full)?);
    if let Some(s) = shared {
        learned.push(trained(Method::Shared, s, &sd.full)?);
    }
    stages.lap("individual");
    Ok((learned, rule))
}

/// NRMSE at the config's depths on the clean test split: every learned method, then the
/// persistence and DMDc floors.
fn nrmse_cells(cfg: &Config, sd: &SystemData, learned: &[Trained], dmdc: &Dmdc) -> Vec<NrmseCell> {
    let range = state_range(&sd.test);
    let row = |predict: &dyn Fn(&slk_sim::State, &[f64]) -> slk_sim::State| {
        finite(cfg.depths.iter().map(|&t| nrmse(&sd.test, t, range, predict)).collect())
    };
    let mut cells: Vec<NrmseCell> = learned
        .iter()
        .map(|t| NrmseCell { method: t.method, values: row(&|x, us| latent_predict(&t.model, x, us)) })
        .collect();
    cells.push(NrmseCell { method: Method::Persistence, values: row(&|x, _| *x) });
    cells.push(NrmseCell { method: Method::Dmdc, values: row(&|x, us| dmdc.predict(x, us)) });
    cells
}

/// The full-state floor's closed loops, one per control variant (on the system's own link,
/// as the learned controllers), the first variant's first episode recorded.
fn floor_loops(setup: &UnitSetup, sd: &SystemData, dmdc: &Dmdc) -> Result<Vec<ControlSummary>> {
    let variants = setup.control_variants();
    variants
        .iter()
        .map(|ccfg| {
            let record = ccfg == &variants[0];
            Ok(run_control_recorded(&sd.scenario, Controller::DmdcMpc(dmdc), &sd.link, ccfg, record)?)
        })
        .collect()
}

/// Both latent controllers on every learned model, then the floor, for every control variant.
fn close_loops(
    cfg: &Config,
    setup: &UnitSetup,
    sd: &SystemData,
    learned: &[Trained],
    floor: &[ControlSummary],
    record: bool,
) -> Result<Vec<ControlCell>> {
    let other_method = other_reading(cfg.lsk.normalisation).1;
    let variants = setup.control_variants();
    let mut control: Vec<ControlCell> = Vec::new();
    for (ccfg, floor) in variants.iter().zip(floor) {
        let record = record && ccfg == &variants[0];
        for t in learned {
            for controller in controllers_of(&t.model, t.decoded.as_ref(), &t.plant) {
                // The oracle is a reference for the config's own loop only.
                if controller.kind().is_oracle() && ccfg != &variants[0] {
                    continue;
                }
                // On the reference system both readings are one model: run it once.
                let same = (sd.small.is_none() && t.method == other_method)
                    .then(|| {
                        control.iter().find(|c| {
                            c.method == Method::Proposed
                                && c.summary.controller == controller.kind()
                                && c.summary.packet_inputs == ccfg.packet_inputs
                                && c.summary.ack == ccfg.ack
                                && c.summary.tracking == ccfg.tracking
                        })
                    })
                    .flatten();
                let summary = match same {
                    Some(c) => c.summary.clone(),
                    None => run_control_recorded(&sd.scenario, controller, &sd.link, ccfg, record)?,
                };
                control.push(ControlCell { method: t.method, summary });
            }
        }
        control.push(ControlCell { method: Method::Dmdc, summary: floor.clone() });
    }
    Ok(control)
}

/// Phase 2 on a target from each of the `lsk.restarts` best-ranked phase-1 restarts. Each
/// controller family gets the fit its own data-only check prefers (ties keep the better-ranked
/// restart; docs/method.md#restarts): the latent MPC the one whose local gain is closest to the
/// target's data controller, the decoded controllers the one with the smallest
/// [`decoded_loop_error`]. The second is returned only when it differs from the first.
pub(super) fn phase2(
    setup: &UnitSetup,
    scenario: &Scenario,
    restarts: &[DskOutcome],
    small: &LinkedData,
    lsk: &LskConfig,
) -> Result<(slk_model::train::LskOutcome, Option<slk_model::train::LskOutcome>)> {
    let mut fits = Vec::new();
    for dsk in restarts.iter().take(lsk.restarts) {
        let o = train_lsk_linked(dsk, small, lsk)?;
        let miss = gain_miss(&o.model, scenario, &setup.control)?;
        let stray = decoded_loop_error(&o.model, small)?;
        fits.push((miss, stray, o));
    }
    let first_min = |key: &dyn Fn(&(f64, f64, slk_model::train::LskOutcome)) -> f64| {
        (0..fits.len()).fold(0, |best, i| if key(&fits[i]) < key(&fits[best]) { i } else { best })
    };
    let (latent, decoded) = (first_min(&|f| f.0), first_min(&|f| f.1));
    let mut fits: Vec<Option<slk_model::train::LskOutcome>> = fits.into_iter().map(|f| Some(f.2)).collect();
    let for_latent = fits[latent].take().expect("each index taken once");
    let for_decoded = if decoded == latent { None } else { fits[decoded].take() };
    Ok((for_latent, for_decoded))
}

/// The moving-goal evaluation of one system: in an L5 > 0 unit at one of
/// `cfg.goal_moves_snr_db`, the proposed model's controllers and the floor with β moved by
/// each of `cfg.goal_moves`, in both frames, on the config's own loop.
fn move_goals(
    cfg: &Config,
    setup: &UnitSetup,
    unit: &Unit,
    sd: &SystemData,
    learned: &[Trained],
    floor: &Dmdc,
) -> Result<Vec<MovedGoal>> {
    let mut out = Vec::new();
    if unit.goal == 0.0 || !cfg.goal_moves_snr_db.contains(&unit.snr_db) {
        return Ok(out);
    }
    let Some(t) = learned.iter().find(|t| t.method == Method::Proposed) else { return Ok(out) };
    let ccfg = &setup.control_variants()[0];
    for frame in [GoalFrame::Absolute, GoalFrame::Relative] {
        for &delta in &cfg.goal_moves {
            let mut controllers: Vec<(Method, Controller<'_>)> =
                controllers_of(&t.model, t.decoded.as_ref(), &t.plant)
                    .into_iter()
                    .map(|c| (Method::Proposed, c))
                    .collect();
            controllers.push((Method::Dmdc, Controller::DmdcMpc(floor)));
            for (method, controller) in controllers {
                let s = run_control_goal(&sd.scenario, controller, &sd.link, ccfg, delta, frame)?;
                out.push(MovedGoal {
                    delta,
                    frame,
                    method,
                    controller: s.controller,
                    score: s.score,
                    reference_score: s.reference_score,
                });
            }
        }
    }
    Ok(out)
}

/// How far the decoded controllers' prediction strays on data that crossed the link: from the
/// decoded estimate Ψ⁻¹(Ψ(x_k)) of every fifth validation state, the full-state model fitted
/// on the training split rolled 10 steps under the data's inputs, against x_{k+10}; the median
/// over starts of the error with each state scaled by its spread in the data.
pub(super) fn decoded_loop_error(model: &slk_core::Model, data: &LinkedData) -> Result<f64> {
    const DEPTH: usize = 10;
    let plant = Dmdc::fit(&data.dataset.train)?;
    let scale = state_spread(&data.dataset.train);
    let d = model.dims().d;
    let mut errors = Vec::new();
    for t in &data.dataset.validation {
        for k in (0..t.inputs.len().saturating_sub(DEPTH)).step_by(5) {
            let mut z = vec![0f32; d];
            let mut xd = [0f32; 4];
            model.encode(&t.states[k].map(|v| v as f32), &mut z)?;
            model.decode(&z, &mut xd)?;
            let pred = plant.predict(&xd.map(f64::from), &t.inputs[k..k + DEPTH]);
            let truth = t.states[k + DEPTH];
            let e = (0..4).map(|i| ((pred[i] - truth[i]) / scale[i]).powi(2)).sum::<f64>().sqrt();
            if e.is_finite() {
                errors.push(e);
            }
        }
    }
    if errors.is_empty() {
        return Ok(f64::INFINITY);
    }
    errors.sort_by(f64::total_cmp);
    Ok(errors[errors.len() / 2])
}

/// Each state's standard deviation over every state of `trajs` (at least 1e-9).
pub(super) fn state_spread(trajs: &[Trajectory]) -> [f64; 4] {
    let states: Vec<&slk_sim::State> = trajs.iter().flat_map(|t| &t.states).collect();
    let n = states.len().max(1) as f64;
    std::array::from_fn(|i| {
        let m = states.iter().map(|x| x[i]).sum::<f64>() / n;
        (states.iter().map(|x| (x[i] - m).powi(2)).sum::<f64>() / n).sqrt().max(1e-9)
    })
}

/// The model file a deployment of the decoded controllers needs: `model` with the plant block
/// (the fitted full-state model and its LQR gain at the scenario's target).
pub(super) fn deployable(
    model: &slk_core::Model,
    plant: &Dmdc,
    scenario: &Scenario,
) -> Result<slk_core::Model> {
    let gain = slk_loop::fitted_lqr(plant, &scenario.lqr, scenario.setpoint())?.gain();
    let a: Vec<f32> = plant.a.iter().flatten().map(|&v| v as f32).collect();
    let b: Vec<f32> = plant.b.iter().map(|&v| v as f32).collect();
    let k: Vec<f32> = gain.iter().map(|&v| v as f32).collect();
    Ok(model.with_plant(&a, &b, &k)?)
}

/// Every controller a learned model is scored with, in report order: those that use only what
/// the method learned from data that crossed the link, then the oracle reference.
/// `decoded`, when given, is the fit the decoded controllers (and their oracle reference) use.
pub(super) fn controllers_of<'a>(
    model: &'a slk_core::Model,
    decoded: Option<&'a slk_core::Model>,
    plant: &'a Dmdc,
) -> [Controller<'a>; 4] {
    let dec = decoded.unwrap_or(model);
    [
        Controller::LatentMpc(model),
        Controller::DecodedMpc { model: dec, plant },
        Controller::DecodedLqr { model: dec, plant },
        Controller::OracleLqr(dec),
    ]
}

/// Phase 1 on the reference system; with `restarts` > 1, the fit whose latent MPC's local
/// gain is closest to the data controller's LQR gain (the largest |ln(k_mpc / k_lqr)| over
/// the four states; a sign change is infinitely far; ties keep the earlier restart). Both
/// gains are known without the true plant: the model's, and the controller that collected
/// the data (docs/method.md#restarts).
pub(super) fn phase1(setup: &UnitSetup, scenario: &Scenario, data: &Dataset) -> Result<DskOutcome> {
    Ok(phase1_ranked(setup, scenario, data)?.swap_remove(0))
}

/// Every phase-1 restart, closest gain first (ties keep the earlier restart): the first is
/// [`phase1`]'s.
pub(super) fn phase1_ranked(
    setup: &UnitSetup,
    scenario: &Scenario,
    data: &Dataset,
) -> Result<Vec<DskOutcome>> {
    if setup.dsk.restarts <= 1 {
        return Ok(vec![train_dsk(&setup.dsk, data)?]);
    }
    let mut fits: Vec<(f64, DskOutcome)> = Vec::new();
    for r in 0..setup.dsk.restarts {
        let fit = slk_model::train::train_dsk_restart(&setup.dsk, data, r as u8)?;
        let miss = gain_miss(&fit.model, scenario, &setup.control)?;
        fits.push((miss, fit));
    }
    fits.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(fits.into_iter().map(|f| f.1).collect())
}

/// How far `model`'s latent-MPC local gain is from the gain of the controller that collected
/// `scenario`'s data: the largest |ln(k_mpc / k_lqr)| over the four states, a sign change
/// infinitely far.
pub(super) fn gain_miss(
    model: &slk_core::Model,
    scenario: &Scenario,
    control: &slk_loop::ControlConfig,
) -> Result<f64> {
    let lqr = scenario.rule_follower()?.lqr.gain();
    let k = slk_loop::latent_mpc_gain(model, scenario, control)?;
    Ok((0..4)
        .map(|j| {
            let want = -lqr[j]; // u = −K (x − x*): du/dx = −K
            if k[j] * want > 0.0 { (k[j] / want).ln().abs() } else { f64::INFINITY }
        })
        .fold(0.0, f64::max))
}

/// Runs one unit: every method on every system. `record` keeps the first closed-loop
/// episode of each controller; `models`, when given, receives the trained `.slk` files.
pub fn run_unit(cfg: &Config, unit: &Unit, record: bool, models: Option<&Path>) -> Result<UnitResult> {
    run_unit_with(cfg, unit, record, models, None)
}

/// [`run_unit`] taking the data sets and the floors from `cache` where another unit of the
/// same (SNR, seed) computed them; the result is the same either way. (Over 80 lines on purpose: the
/// unit's stages in order, each a call and a timer lap.)
pub fn run_unit_with(
    cfg: &Config,
    unit: &Unit,
    record: bool,
    models: Option<&Path>,
    cache: Option<&RunCache>,
) -> Result<UnitResult> {
    cfg.validate()?;
    let t0 = Instant::now();
    let mut stages = Stages { mark: t0, seconds: Vec::new() };
    let setup = UnitSetup::new(cfg, unit);
    let data = match cache {
        Some(c) => c.data(unit, || collect_data(cfg, unit))?,
        None => std::sync::Arc::new(collect_data(cfg, unit)?),
    };
    stages.lap("data");
    let reference = data
        .iter()
        .find(|s| s.scenario.system.id == cfg.reference)
        .ok_or(Error::InvalidConfig { field: "reference", reason: "must be one of `systems`".into() })?;
    let restarts = phase1_ranked(&setup, &reference.scenario, &reference.full.dataset)?;
    stages.lap("phase 1");
    // With L5 on, each pooled sample is weighed with its own system's gain.
    let pooled: Vec<Dataset> = data.iter().map(|s| s.full.dataset.clone()).collect();
    let shared = Some(train_shared(&setup.dsk, &pooled)?);
    stages.lap("shared");
    let models = models.map(|dir| dir.join(unit.name()));
    if let Some(dir) = &models {
        create_dir(dir)?;
    }
    let save = |name: String, m: &slk_core::Model| -> Result<()> {
        match &models {
            Some(dir) => write_atomic(&dir.join(name), &m.to_bytes()),
            None => Ok(()),
        }
    };
    if let Some(s) = &shared {
        save("shared.slk".into(), &s.model)?;
    }
    let mut systems = Vec::new();
    for sd in data.iter() {
        let id = sd.scenario.system.id;
        let (learned, rule) = train_system(cfg, &setup, sd, &restarts, shared.as_ref(), &mut stages)?;
        for t in learned.iter().filter(|t| t.method != Method::Shared) {
            save(
                format!("{}_system{id}.slk", t.method.name()),
                &deployable(&t.model, &t.plant, &sd.scenario)?,
            )?;
            if let Some(d) = &t.decoded {
                save(
                    format!("{}_system{id}_decoded.slk", t.method.name()),
                    &deployable(d, &t.plant, &sd.scenario)?,
                )?;
            }
        }
        let make = || -> Result<Floor> {
            let dmdc = Dmdc::fit(&sd.full.dataset.train)?;
            let control = floor_loops(&setup, sd, &dmdc)?;
            Ok(Floor { dmdc, control })
        };
        let floor = match cache {
            Some(c) => c.floor(id, unit.snr_db, unit.seed, make)?,
            None => std::sync::Arc::new(make()?),
        };
        let floor_control: Vec<ControlSummary> = floor
            .control
            .iter()
            .map(|c| ControlSummary { episode: if record { c.episode.clone() } else { None }, ..c.clone() })
            .collect();
        let nrmse = nrmse_cells(cfg, sd, &learned, &floor.dmdc);
        let mut samples: Vec<(Method, Samples)> = learned.iter().map(|t| (t.method, t.samples)).collect();
        samples.push((Method::Dmdc, ledger_of(&sd.full)));
        stages.lap("evaluation");
        let control = close_loops(cfg, &setup, sd, &learned, &floor_control, record)?;
        let moved_goals = move_goals(cfg, &setup, unit, sd, &learned, &floor.dmdc)?;
        stages.lap("control");
        let latent_rule_robustness = match &rule {
            Some(r) => {
                let v = sd
                    .test
                    .iter()
                    .map(|t| rule_robustness(&learned[0].model, r, t))
                    .collect::<slk_model::Result<Vec<f64>>>()?;
                Some(v.iter().sum::<f64>() / v.len().max(1) as f64)
            }
            None => None,
        };
        systems.push(SystemResult {
            system: id,
            beta: sd.scenario.system.beta,
            rule: cfg.rule_of(id, &sd.scenario),
            nrmse,
            samples,
            control,
            latent_rule_robustness,
            latent_rule: rule.map(|r| r.text),
            epochs: learned.iter().map(|t| (t.method, t.epochs)).collect(),
            physics: learned
                .iter()
                .map(|t| Ok((t.method, linear_check(&t.model, &sd.scenario, &setup.control)?)))
                .collect::<Result<_>>()?,
            curves: learned.into_iter().map(|t| (t.method, t.curve)).collect(),
            moved_goals,
        });
    }
    Ok(UnitResult {
        unit: *unit,
        systems,
        seconds: t0.elapsed().as_secs_f64(),
        stage_seconds: stages.seconds,
    })
}

fn finite(v: Vec<f64>) -> Vec<Option<f64>> {
    v.into_iter().map(|x| x.is_finite().then_some(x)).collect()
}
