//! The paper's experiment (SPEC §2, §4–§6) as units of work: one unit per (d, SNR, seed, L5
//! weight) trains every method on data received over the link, evaluates the NRMSE against
//! the floors, counts the uplink samples, and closes the loop with every controller. Units
//! are independent and seeded, so they run on any number of threads with the same bits, and a
//! finished unit's file lets `--resume` skip it.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use slk_channel::LinkParams;
use slk_sim::{Dataset, DatasetConfig, Scenario, Trajectory};

use crate::config::Config;
use crate::error::{Error, Result};
use crate::eval::{ControlSummary, ControllerKind, run_control_recorded};
use crate::eval::{Dmdc, latent_predict, nrmse, state_range};
use crate::model::LossWeights;
use crate::output::{create_dir, read_text, write_atomic};
use crate::train::{DskConfig, train_dsk, train_individual_linked, train_shared};
use crate::train::{LinkedData, collect_over_link};
use crate::train::{LskConfig, Normalisation, rule_robustness, train_lsk_linked};

/// A method of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The paper's method: DSK on the reference system, DSK + LSK (10 % of the data) elsewhere.
    Proposed,
    /// The proposed method with phase 2 refitting the normalisation on the target system's
    /// data (SPEC §4's other reading); run when the config's phase 2 uses the reference's.
    ProposedPerSystem,
    /// Baseline 1: a full model per system on all its data, with the logic loss.
    Individual,
    /// Baseline 2: one model on the pooled data of every system.
    Shared,
    /// Floor: `x̃_{k+1} = x_k`.
    Persistence,
    /// Floor: least-squares linear model on full states, fitted on the system's received data.
    Dmdc,
}

impl Method {
    /// Every method in report order.
    pub const ALL: [Method; 6] = [
        Method::Proposed,
        Method::ProposedPerSystem,
        Method::Individual,
        Method::Shared,
        Method::Persistence,
        Method::Dmdc,
    ];

    /// The name used in reports and file names.
    pub fn name(self) -> &'static str {
        match self {
            Method::Proposed => "proposed",
            Method::ProposedPerSystem => "proposed-per-system",
            Method::Individual => "individual",
            Method::Shared => "shared",
            Method::Persistence => "persistence",
            Method::Dmdc => "dmdc",
        }
    }
}

/// One cell of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Unit {
    /// Latent dimension d.
    pub latent_dim: usize,
    /// Mean link SNR (dB).
    pub snr_db: f64,
    /// Seed of data, initialisation, shuffling, link and episodes.
    pub seed: u64,
    /// L5 weight.
    pub goal: f64,
}

impl Unit {
    /// A file-name-safe identifier, e.g. `d2_snr15_seed0_goal0`.
    pub fn name(&self) -> String {
        format!("d{}_snr{}_seed{}_goal{}", self.latent_dim, self.snr_db, self.seed, self.goal)
    }
}

/// Every unit of a config, in report order (d, SNR, seed, L5 weight).
pub fn units(cfg: &Config) -> Vec<Unit> {
    let mut out = Vec::new();
    for &latent_dim in &cfg.latent_dims {
        for &snr_db in &cfg.snr_db {
            for &seed in &cfg.seeds {
                for &goal in &cfg.goal_weights {
                    out.push(Unit { latent_dim, snr_db, seed, goal });
                }
            }
        }
    }
    out
}

/// Uplink cost of the training data a method used for one system.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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
pub struct NrmseCell {
    /// The method.
    pub method: Method,
    /// One value per depth of the config; `None` where the rollout left the finite numbers.
    pub values: Vec<Option<f64>>,
}

fn finite(v: Vec<f64>) -> Vec<Option<f64>> {
    v.into_iter().map(|x| x.is_finite().then_some(x)).collect()
}

/// One controller of one method on one system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlCell {
    /// The method whose model the controller uses.
    pub method: Method,
    /// The outcome.
    pub summary: ControlSummary,
}

/// What one unit measured on one system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SystemResult {
    /// Paper system id.
    pub system: u8,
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
}

/// Everything one unit measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnitResult {
    /// The unit.
    pub unit: Unit,
    /// One entry per system, in config order.
    pub systems: Vec<SystemResult>,
    /// Wall-clock seconds the unit took.
    pub seconds: f64,
    /// Seconds per stage (data, phase 1, shared, phase 2, individual, evaluation, control).
    pub stage_seconds: Vec<(String, f64)>,
}

/// Where a run writes, and what it has.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The validated config.
    pub config: Config,
    /// The run folder.
    pub out: PathBuf,
}

/// What a progress callback is told.
#[derive(Debug, Clone)]
pub struct Progress {
    /// Units finished (computed or resumed).
    pub done: usize,
    /// Units in all.
    pub total: usize,
    /// The unit just finished.
    pub unit: Unit,
    /// Whether it came from an earlier run's file.
    pub resumed: bool,
}

impl Experiment {
    /// Prepares the run folder `out` for `config`: a new folder must not exist yet unless
    /// `resume`, in which case its saved config must equal `config`.
    pub fn create(config: Config, out: &Path, resume: bool) -> Result<Experiment> {
        config.validate()?;
        let saved = out.join("config.toml");
        if resume {
            let text = read_text(&saved)?;
            let old = Config::from_toml(&text, &saved.display().to_string())?;
            if old != config {
                return Err(Error::Data(format!(
                    "{} holds a run of another config; resume it with that config (or start a new folder)",
                    out.display()
                )));
            }
        } else {
            if out.exists() {
                return Err(Error::Data(format!(
                    "{} exists; pass --resume to finish that run, or choose another folder",
                    out.display()
                )));
            }
            create_dir(out)?;
            write_atomic(&saved, config.to_toml().as_bytes())?;
        }
        for sub in ["units", "models"] {
            create_dir(&out.join(sub))?;
        }
        Ok(Experiment { config, out: out.to_path_buf() })
    }

    fn unit_path(&self, u: &Unit) -> PathBuf {
        self.out.join("units").join(format!("{}.json", u.name()))
    }

    /// Runs every unit not yet on disk, on the config's threads; returns all results in order.
    pub fn run(&self, progress: &(dyn Fn(&Progress) + Sync)) -> Result<Vec<UnitResult>> {
        let all = units(&self.config);
        let total = all.len();
        let results: Mutex<Vec<Option<UnitResult>>> = Mutex::new(vec![None; total]);
        let done = AtomicUsize::new(0);
        let mut todo = Vec::new();
        for (i, u) in all.iter().enumerate() {
            let path = self.unit_path(u);
            if path.exists()
                && let Ok(text) = read_text(&path)
                && let Ok(r) = serde_json::from_str::<UnitResult>(&text)
                && r.unit == *u
            {
                results.lock().expect("no worker panics")[i] = Some(r);
                let n = done.fetch_add(1, Ordering::SeqCst) + 1;
                progress(&Progress { done: n, total, unit: *u, resumed: true });
            } else {
                todo.push(i);
            }
        }
        let threads = match self.config.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
        .min(todo.len().max(1));
        let next = AtomicUsize::new(0);
        let failed = AtomicBool::new(false);
        let first_error: Mutex<Option<Error>> = Mutex::new(None);
        std::thread::scope(|s| {
            for _ in 0..threads {
                s.spawn(|| {
                    while !failed.load(Ordering::SeqCst) {
                        let j = next.fetch_add(1, Ordering::SeqCst);
                        let Some(&i) = todo.get(j) else { break };
                        let u = all[i];
                        let outcome = run_unit(&self.config, &u, i == 0, Some(&self.out.join("models")))
                            .and_then(|r| {
                                let json = serde_json::to_string(&r).expect("results serialise");
                                write_atomic(&self.unit_path(&u), json.as_bytes())?;
                                Ok(r)
                            });
                        match outcome {
                            Ok(r) => {
                                results.lock().expect("no worker panics")[i] = Some(r);
                                let n = done.fetch_add(1, Ordering::SeqCst) + 1;
                                progress(&Progress { done: n, total, unit: u, resumed: false });
                            }
                            Err(e) => {
                                failed.store(true, Ordering::SeqCst);
                                let mut slot = first_error.lock().expect("no worker panics");
                                if slot.is_none() {
                                    *slot = Some(Error::Data(format!("unit {}: {e}", u.name())));
                                }
                            }
                        }
                    }
                });
            }
        });
        if let Some(e) = first_error.into_inner().expect("no worker panics") {
            return Err(e);
        }
        Ok(results
            .into_inner()
            .expect("no worker panics")
            .into_iter()
            .map(|r| r.expect("every unit ran"))
            .collect())
    }
}

/// Per-stream link seeds: one per (seed, system, data set).
fn link_seed(seed: u64, system: u8, which: u64) -> u64 {
    seed.wrapping_mul(0xA24B_AED4_963E_E407) ^ (u64::from(system) << 48) ^ (which << 40) ^ 0x5EED
}

struct SystemData {
    scenario: Scenario,
    /// All trajectories, sent over the link (train + validation); test kept clean.
    full: LinkedData,
    /// The phase-2 share (train + validation over the link), when not the reference.
    small: Option<LinkedData>,
    test: Vec<Trajectory>,
}

/// Runs one unit: every method on every system. `record` keeps the first closed-loop
/// episode of each controller; `models`, when given, receives the trained `.slk` files.
pub fn run_unit(cfg: &Config, unit: &Unit, record: bool, models: Option<&Path>) -> Result<UnitResult> {
    let t0 = Instant::now();
    let mut stages: Vec<(String, f64)> = Vec::new();
    let mut mark = Instant::now();
    let mut lap = |name: &str, stages: &mut Vec<(String, f64)>| {
        let now = Instant::now();
        let dt = (now - mark).as_secs_f64();
        mark = now;
        match stages.iter_mut().find(|s| s.0 == name) {
            Some(s) => s.1 += dt,
            None => stages.push((name.to_string(), dt)),
        }
    };
    let link = LinkParams { mean_snr_db: unit.snr_db, ..cfg.link };
    let weights = LossWeights { goal: unit.goal, ..cfg.dsk.weights };
    let dsk_cfg = DskConfig { latent_dim: unit.latent_dim, seed: unit.seed, weights, ..cfg.dsk };
    let lsk_cfg =
        LskConfig { seed: unit.seed, weights: LossWeights { goal: unit.goal, ..cfg.lsk.weights }, ..cfg.lsk };
    let full_cfg = DatasetConfig { trajectories: cfg.trajectories, ..Default::default() };
    let small_cfg = DatasetConfig { trajectories: cfg.adapt_trajectories(), ..Default::default() };
    let mut data = Vec::new();
    for &id in &cfg.systems {
        let scenario = Scenario::paper(id)?;
        let full = Dataset::generate(&scenario, &full_cfg, unit.seed)?;
        let test = full.test.clone();
        let small = if id == cfg.reference {
            None
        } else {
            // The first trajectories of the same recipe; its own test split is not used.
            let s = Dataset::generate(&scenario, &small_cfg, unit.seed)?;
            Some(collect_over_link(&s, &link, link_seed(unit.seed, id, 1))?)
        };
        let full = collect_over_link(&full, &link, link_seed(unit.seed, id, 0))?;
        data.push(SystemData { scenario, full, small, test });
    }
    lap("data", &mut stages);
    let reference = data.iter().find(|s| s.scenario.system.id == cfg.reference).expect("validated");
    let dsk = train_dsk(&dsk_cfg, &reference.full.dataset)?;
    lap("phase 1", &mut stages);
    let shared = if unit.goal == 0.0 {
        let pooled: Vec<Dataset> = data.iter().map(|s| s.full.dataset.clone()).collect();
        Some(train_shared(&dsk_cfg, &pooled)?)
    } else {
        None // L5 needs one system's LQR gain; the pooled model has none
    };
    lap("shared", &mut stages);
    let models = models.map(|dir| dir.join(unit.name()));
    if let Some(dir) = &models {
        create_dir(dir)?;
    }
    let save = |name: String, m: &slk_core::Model| -> Result<()> {
        if let Some(dir) = &models {
            write_atomic(&dir.join(name), &m.to_bytes())?;
        }
        Ok(())
    };
    if let Some(s) = &shared {
        save("shared.slk".into(), &s.model)?;
    }
    let mut systems = Vec::new();
    for sd in &data {
        let id = sd.scenario.system.id;
        let ledger_of = |l: &LinkedData| Samples {
            attempted: l.ledger.uplink.packets_attempted,
            delivered: l.ledger.uplink.packets_delivered,
            bits: l.ledger.uplink.bits_attempted,
        };
        let (proposed, rule, proposed_epochs) = match &sd.small {
            None => (dsk.model.clone(), None, dsk.best_epoch + 1),
            Some(small) => {
                let o = train_lsk_linked(&dsk, small, &lsk_cfg)?;
                (o.model, o.rule, o.best_epoch + 1)
            }
        };
        lap("phase 2", &mut stages);
        // The other normalisation reading, when the config's is the reference's.
        let per_system = match &sd.small {
            Some(small) if cfg.lsk.normalisation == Normalisation::Reference => {
                let c = LskConfig { normalisation: Normalisation::PerSystem, ..lsk_cfg };
                let o = train_lsk_linked(&dsk, small, &c)?;
                Some((o.model, o.best_epoch + 1))
            }
            None if cfg.lsk.normalisation == Normalisation::Reference => {
                Some((dsk.model.clone(), dsk.best_epoch + 1))
            }
            _ => None,
        };
        let proposed_samples = ledger_of(sd.small.as_ref().unwrap_or(&sd.full));
        let (individual, _) = train_individual_linked(&dsk_cfg, &lsk_cfg, &sd.full)?;
        lap("individual", &mut stages);
        save(format!("proposed_system{id}.slk"), &proposed)?;
        if let Some((m, _)) = &per_system {
            save(format!("proposed-per-system_system{id}.slk"), m)?;
        }
        save(format!("individual_system{id}.slk"), &individual.model)?;
        let dmdc = Dmdc::fit(&sd.full.dataset.train)?;
        // NRMSE on the clean test split.
        let range = state_range(&sd.test);
        let latent_row = |m: &slk_core::Model| {
            finite(
                cfg.depths
                    .iter()
                    .map(|&t| nrmse(&sd.test, t, range, |x, us| latent_predict(m, x, us)))
                    .collect(),
            )
        };
        let mut nrmse_cells = vec![NrmseCell { method: Method::Proposed, values: latent_row(&proposed) }];
        if let Some((m, _)) = &per_system {
            nrmse_cells.push(NrmseCell { method: Method::ProposedPerSystem, values: latent_row(m) });
        }
        nrmse_cells.push(NrmseCell { method: Method::Individual, values: latent_row(&individual.model) });
        if let Some(s) = &shared {
            nrmse_cells.push(NrmseCell { method: Method::Shared, values: latent_row(&s.model) });
        }
        nrmse_cells.push(NrmseCell {
            method: Method::Persistence,
            values: finite(cfg.depths.iter().map(|&t| nrmse(&sd.test, t, range, |x, _| *x)).collect()),
        });
        nrmse_cells.push(NrmseCell {
            method: Method::Dmdc,
            values: finite(
                cfg.depths.iter().map(|&t| nrmse(&sd.test, t, range, |x, us| dmdc.predict(x, us))).collect(),
            ),
        });
        let mut samples = vec![(Method::Proposed, proposed_samples)];
        if per_system.is_some() {
            samples.push((Method::ProposedPerSystem, proposed_samples));
        }
        samples.push((Method::Individual, ledger_of(&sd.full)));
        if shared.is_some() {
            samples.push((Method::Shared, ledger_of(&sd.full)));
        }
        samples.push((Method::Dmdc, ledger_of(&sd.full)));
        lap("evaluation", &mut stages);
        // Closed loop.
        let ccfg = crate::eval::ControlConfig { seed: unit.seed, ..cfg.control };
        let mut control = Vec::new();
        let mut learned: Vec<(Method, &slk_core::Model)> = vec![(Method::Proposed, &proposed)];
        if let Some((m, _)) = &per_system {
            learned.push((Method::ProposedPerSystem, m));
        }
        learned.push((Method::Individual, &individual.model));
        if let Some(s) = &shared {
            learned.push((Method::Shared, &s.model));
        }
        for (method, m) in learned {
            for kind in [ControllerKind::LatentMpc, ControllerKind::DecodedLqr] {
                // On the reference system both proposed readings are the same DSK model.
                let same = (method == Method::ProposedPerSystem && sd.small.is_none())
                    .then(|| {
                        control.iter().find(|c: &&ControlCell| {
                            c.method == Method::Proposed && c.summary.controller == kind
                        })
                    })
                    .flatten();
                let summary = match same {
                    Some(c) => c.summary.clone(),
                    None => run_control_recorded(&sd.scenario, kind, Some(m), None, &link, &ccfg, record)?,
                };
                control.push(ControlCell { method, summary });
            }
        }
        let summary = run_control_recorded(
            &sd.scenario,
            ControllerKind::DmdcMpc,
            None,
            Some(&dmdc),
            &link,
            &ccfg,
            record,
        )?;
        control.push(ControlCell { method: Method::Dmdc, summary });
        lap("control", &mut stages);
        let latent_rule_robustness = match &rule {
            Some(r) => {
                let v: Result<Vec<f64>> = sd.test.iter().map(|t| rule_robustness(&proposed, r, t)).collect();
                let v = v?;
                Some(v.iter().sum::<f64>() / v.len().max(1) as f64)
            }
            None => None,
        };
        let mut epochs = vec![(Method::Proposed, proposed_epochs)];
        if let Some((_, e)) = &per_system {
            epochs.push((Method::ProposedPerSystem, *e));
        }
        epochs.push((Method::Individual, individual.best_epoch + 1));
        if let Some(s) = &shared {
            epochs.push((Method::Shared, s.best_epoch + 1));
        }
        systems.push(SystemResult {
            system: id,
            nrmse: nrmse_cells,
            samples,
            control,
            latent_rule_robustness,
            latent_rule: rule.map(|r| r.text),
            epochs,
        });
    }
    Ok(UnitResult { unit: *unit, systems, seconds: t0.elapsed().as_secs_f64(), stage_seconds: stages })
}
