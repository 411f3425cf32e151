//! The paper's experiment (docs/link.md, §4–§6) as units of work: one unit per (d, SNR, seed, L5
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

use crate::config::{Config, McapEpisodes};
use crate::error::{Error, Result};
use crate::experiment::efficiency::{EfficiencyResult, efficiency_units, run_efficiency};
use crate::experiment::shared::{Floor, RunCache};
use crate::output::{create_dir, read_text, write_atomic};
use slk_loop::{
    ControlSummary, Controller, ControllerKind, GoalFrame, LinearCheck, linear_check, run_control_goal,
    run_control_recorded,
};
use slk_loop::{Dmdc, latent_predict, nrmse, state_range};
use slk_model::LossWeights;
use slk_model::train::{
    DskConfig, DskOutcome, EpochLog, LatentRule, train_dsk, train_individual_linked, train_shared,
};
use slk_model::train::{LinkedData, collect_over_link};
use slk_model::train::{LskConfig, Normalisation, rule_robustness, train_lsk_linked};

/// A method of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The paper's method: DSK on the reference system, DSK + LSK (10 % of the data) elsewhere.
    Proposed,
    /// The proposed method with phase 2 refitting the normalisation on the target system's
    /// data; run when the config's phase 2 uses the reference's statistics.
    ProposedPerSystem,
    /// The proposed method with phase 2 keeping the reference system's normalisation; run
    /// when the config's phase 2 refits it per system.
    ProposedReference,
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
    pub const ALL: [Method; 7] = [
        Method::Proposed,
        Method::ProposedPerSystem,
        Method::ProposedReference,
        Method::Individual,
        Method::Shared,
        Method::Persistence,
        Method::Dmdc,
    ];

    /// Whether this is one of the proposed method's readings (trained by phase 2 on a target).
    pub fn is_proposed(self) -> bool {
        matches!(self, Method::Proposed | Method::ProposedPerSystem | Method::ProposedReference)
    }

    /// The name used in reports and file names.
    pub fn name(self) -> &'static str {
        match self {
            Method::Proposed => "proposed",
            Method::ProposedPerSystem => "proposed-per-system",
            Method::ProposedReference => "proposed-reference",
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

/// Removes the temporary files (`.NAME.tmpPID`) a killed writer left in `dir`.
fn remove_stale_temporaries(dir: &Path) -> Result<()> {
    let io = |e: std::io::Error| Error::Io { path: dir.display().to_string(), source: e };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if name.starts_with('.') && name.contains(".tmp") && path.is_file() {
            std::fs::remove_file(&path)
                .map_err(|e| Error::Io { path: path.display().to_string(), source: e })?;
        }
    }
    Ok(())
}

/// Where a run writes, and what it has.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The validated config.
    pub config: Config,
    /// The run folder.
    pub out: PathBuf,
    /// What the run's units share (docs/protocol.md); clones share it.
    shared: std::sync::Arc<RunCache>,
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
                return Err(Error::ConfigMismatch { path: out.display().to_string() });
            }
        } else {
            if out.exists() {
                return Err(Error::RunExists { path: out.display().to_string() });
            }
            create_dir(out)?;
            write_atomic(&saved, config.to_toml().as_bytes())?;
        }
        let subs: &[&str] = if !config.efficiency_on() {
            &["units", "models", "timings"]
        } else {
            &["units", "models", "timings", "efficiency"]
        };
        for &sub in subs {
            create_dir(&out.join(sub))?;
            if resume {
                remove_stale_temporaries(&out.join(sub))?;
            }
        }
        let shared = std::sync::Arc::new(RunCache::for_grid(&units(&config)));
        Ok(Experiment { config, out: out.to_path_buf(), shared })
    }

    fn unit_path(&self, u: &Unit) -> PathBuf {
        self.out.join("units").join(format!("{}.json", u.name()))
    }

    /// A finished unit's file, or why it cannot be used (unreadable, damaged, another unit).
    fn read_unit(path: &Path, u: &Unit) -> std::result::Result<UnitResult, String> {
        let text = read_text(path).map_err(|e| e.to_string())?;
        let r: UnitResult = serde_json::from_str(&text).map_err(|e| format!("damaged unit file ({e})"))?;
        if r.unit != *u {
            return Err(format!("the file holds unit {}", r.unit.name()));
        }
        Ok(r)
    }

    /// The run folder `out` of a finished run, opened to read (its config.toml), for
    /// re-rendering the report from its units without computing anything.
    pub fn open(out: &Path) -> Result<Experiment> {
        let saved = out.join("config.toml");
        let config = Config::from_toml(&read_text(&saved)?, &saved.display().to_string())?;
        Ok(Experiment { config, out: out.to_path_buf(), shared: Default::default() })
    }

    /// Every unit's result from its file, in order; a missing or damaged file is an error
    /// naming it.
    pub fn load_units(&self) -> Result<Vec<UnitResult>> {
        units(&self.config)
            .iter()
            .map(|u| {
                let path = self.unit_path(u);
                Self::read_unit(&path, u).map_err(|why| Error::Data(format!("{}: {why}", path.display())))
            })
            .collect()
    }

    fn efficiency_path(&self, u: &Unit) -> PathBuf {
        self.out.join("efficiency").join(format!("{}.json", u.name()))
    }

    /// The data-efficiency curves on disk, one per seed (none when the config asks for none);
    /// a missing or damaged file is an error naming it.
    pub fn load_efficiency(&self) -> Result<Vec<EfficiencyResult>> {
        if !self.config.efficiency_on() {
            return Ok(Vec::new());
        }
        efficiency_units(&self.config)
            .iter()
            .map(|u| {
                let path = self.efficiency_path(u);
                let text = read_text(&path)?;
                serde_json::from_str(&text)
                    .map_err(|e| Error::Data(format!("{}: damaged efficiency file ({e})", path.display())))
            })
            .collect()
    }

    /// Computes the data-efficiency curves (the config's `efficiency` shares) not yet on disk,
    /// on the config's threads, and writes each atomically.
    pub fn run_efficiency(&self) -> Result<()> {
        if !self.config.efficiency_on() {
            return Ok(());
        }
        let todo: Vec<Unit> = efficiency_units(&self.config)
            .into_iter()
            .filter(|u| {
                let path = self.efficiency_path(u);
                let ok =
                    read_text(&path).ok().and_then(|t| serde_json::from_str::<EfficiencyResult>(&t).ok());
                ok.is_none_or(|r| r.unit != *u)
            })
            .collect();
        par_map(self.config.threads, &todo, |u| {
            let r = run_efficiency(&self.config, u)
                .map_err(|e| Error::Unit { unit: u.name(), source: Box::new(e) })?;
            let json = serde_json::to_string(&r).expect("results serialise");
            write_atomic(&self.efficiency_path(u), json.as_bytes())
        })?;
        Ok(())
    }

    /// Whether unit number `index` (in [`units`] order) keeps its episodes for the MCAP log
    /// (the config's `mcap`: the first unit, all or none).
    pub fn records(config: &Config, index: usize) -> bool {
        match config.mcap {
            McapEpisodes::First => index == 0,
            McapEpisodes::All => true,
            McapEpisodes::None => false,
        }
    }

    /// The units still to compute, with their index in [`units`] order, and the finished ones
    /// read back from their files. A unit file that cannot be read back is named on stderr
    /// and its unit counted as still to compute.
    pub fn pending(&self) -> (Vec<(usize, Unit)>, Vec<(usize, UnitResult)>) {
        #![allow(clippy::type_complexity)] // (to compute, finished), each with its grid index
        let (mut todo, mut done) = (Vec::new(), Vec::new());
        for (i, u) in units(&self.config).into_iter().enumerate() {
            let path = self.unit_path(&u);
            match path.exists().then(|| Self::read_unit(&path, &u)) {
                Some(Ok(r)) => done.push((i, r)),
                Some(Err(why)) => {
                    eprintln!("slk-train: warning: {}: {why}; computing the unit again", path.display());
                    todo.push((i, u));
                }
                None => todo.push((i, u)),
            }
        }
        (todo, done)
    }

    /// Computes unit number `index` of the grid (its models into the run folder's `models/`),
    /// without writing its result.
    pub fn compute(&self, index: usize, unit: &Unit) -> Result<UnitResult> {
        let record = Self::records(&self.config, index);
        run_unit_with(&self.config, unit, record, Some(&self.out.join("models")), Some(&self.shared))
    }

    /// How many floors (per system, SNR and seed) this run has computed for its units to share.
    pub fn floors_computed(&self) -> usize {
        self.shared.floors_computed()
    }

    /// How many times this run has generated its systems' data sets and sent them over the
    /// link (once per SNR and seed when its units share them).
    pub fn data_sets_computed(&self) -> usize {
        self.shared.data_sets_computed()
    }

    /// Writes a unit's result atomically into `units/` (and, when it was measured, its
    /// wall-clock time into `timings/`); the unit must be one of the config's.
    pub fn save(&self, r: &UnitResult) -> Result<()> {
        if !units(&self.config).contains(&r.unit) {
            return Err(Error::Data(format!("unit {} is not one of the run's units", r.unit.name())));
        }
        let json = serde_json::to_string(r).expect("results serialise");
        let timing = serde_json::json!({ "seconds": r.seconds, "stages": r.stage_seconds });
        if r.seconds > 0.0 {
            let tpath = self.out.join("timings").join(format!("{}.json", r.unit.name()));
            write_atomic(&tpath, timing.to_string().as_bytes())?;
        }
        write_atomic(&self.unit_path(&r.unit), json.as_bytes())
    }

    /// Runs every unit not yet on disk, on the config's threads; returns all results in order.
    /// A unit file that cannot be read back is named on stderr and its unit computed again.
    pub fn run(&self, progress: &(dyn Fn(&Progress) + Sync)) -> Result<Vec<UnitResult>> {
        let total = units(&self.config).len();
        let results: Mutex<Vec<Option<UnitResult>>> = Mutex::new(vec![None; total]);
        let done = AtomicUsize::new(0);
        let (mut todo, finished) = self.pending();
        // The units of one (SNR, seed) one after the other, so the data sets they share are
        // let go early (the grid's order has d outermost); results keep the grid's order.
        let place = |u: &Unit| {
            let at = |v: &[f64], x: f64| v.iter().position(|&y| y.to_bits() == x.to_bits());
            (at(&self.config.snr_db, u.snr_db), self.config.seeds.iter().position(|&s| s == u.seed))
        };
        todo.sort_by_key(|(_, u)| place(u));
        for (i, r) in finished {
            let n = done.fetch_add(1, Ordering::SeqCst) + 1;
            progress(&Progress { done: n, total, unit: r.unit, resumed: true });
            results.lock().expect("no worker panics")[i] = Some(r);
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
                        let Some(&(i, u)) = todo.get(j) else { break };
                        let outcome = self.compute(i, &u).and_then(|r| self.save(&r).map(|()| r));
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
                                    *slot = Some(Error::Unit { unit: u.name(), source: Box::new(e) });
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

/// Maps `f` over `jobs` on `threads` workers (0: one per core), in order; the first error
/// stops the workers and is returned.
pub(super) fn par_map<T: Sync, R: Send>(
    threads: usize,
    jobs: &[T],
    f: impl Fn(&T) -> Result<R> + Sync,
) -> Result<Vec<R>> {
    let threads = match threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
    .min(jobs.len().max(1));
    let slots: Mutex<Vec<Option<Result<R>>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    let (next, failed) = (AtomicUsize::new(0), AtomicBool::new(false));
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                while !failed.load(Ordering::SeqCst) {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(job) = jobs.get(i) else { break };
                    let r = f(job);
                    failed.fetch_or(r.is_err(), Ordering::SeqCst);
                    slots.lock().expect("no worker panics")[i] = Some(r);
                }
            });
        }
    });
    let mut out = Vec::with_capacity(jobs.len());
    for r in slots.into_inner().expect("no worker panics") {
        match r {
            Some(r) => out.push(r?),
            None => break, // not started after another job failed; that error came first
        }
    }
    Ok(out)
}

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
        let untracked = slk_loop::ControlConfig { tracking: false, ..self.control };
        let plain = slk_loop::ControlConfig { packet_inputs: 1, ack: false, ..untracked };
        let mut out = vec![self.control];
        for v in [untracked, plain] {
            if !out.contains(&v) {
                out.push(v);
            }
        }
        out
    }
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
