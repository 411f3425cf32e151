//! The experiment's configuration (docs/link.md, §4–§6): the grid of latent dimensions, SNRs, seeds
//! and L5 weights, the data amounts, and the settings of every stage. Read from TOML; every
//! field defaults to the value in `config/default.toml` (a test keeps the two equal).

use std::path::Path;

use serde::{Deserialize, Serialize};
use slk_channel::LinkParams;
use slk_sim::{Scenario, Stream};

use crate::error::{Error, Result};
use slk_loop::ControlConfig;
use slk_model::train::DskConfig;
use slk_model::train::LskConfig;

/// The commented default configuration, as `--print-config` prints it.
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");

/// A named set of training defaults; fields a config gives override it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Train every phase to convergence (default): batches of 64, Adam at 6e-3 annealed along
    /// a cosine to 1e-5 over 50 epochs (phase 2: 100), stopped earlier after 20 flat epochs.
    #[default]
    Converged,
    /// The earlier default: batches of 256, Adam at 2e-3 halved on plateaus, until 20 flat
    /// epochs or the cap of 400 (phase 2: 1000); 2.4 to 2.6 times the training time of
    /// `converged` (docs/method.md, "training presets").
    Plateau,
    /// The paper's literal training: batches of 256, 50 epochs, patience 10, constant
    /// learning rate.
    Paper,
}

impl Preset {
    /// The name in configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Converged => "converged",
            Preset::Plateau => "plateau",
            Preset::Paper => "paper",
        }
    }
}

/// Which units' closed-loop episodes go into MCAP logs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum McapEpisodes {
    /// The first unit's, as `episodes.mcap` (default).
    #[default]
    First,
    /// Every unit's, one file per unit under `mcap/` (and the first also as `episodes.mcap`).
    All,
    /// None.
    None,
}

/// A user-defined cart-pole of the config, run beside (or instead of) the paper's systems.
/// Plant i of `plants` (0-based) takes the system id [`PLANT_ID_BASE`] + i in results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// A name for reports (free text).
    pub name: String,
    /// Pole (point) mass m in kg, > 0.
    pub pole_mass: f64,
    /// Cart mass M in kg, > 0.
    pub cart_mass: f64,
    /// Pivot-to-mass distance l in m, > 0.
    pub pole_length: f64,
    /// Gravity in m/s² (default 9.81).
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// Viscous cart friction in N·s/m (default 0).
    #[serde(default)]
    pub cart_friction: f64,
    /// Viscous pivot friction in N·m·s/rad (default 0).
    #[serde(default)]
    pub pivot_friction: f64,
    /// Rule target β: the cart position to hold (m, |β| <= 20).
    pub beta: f64,
    /// Rule tolerance ε around β (m, default 0.2).
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
    /// The plant's rule as STL text over `p`, `v`, `theta`, `omega` (default the template
    /// `always[151,251]((p >= β − ε) && (p <= β + ε))`). It is the rule reports show and the
    /// episode logs monitor; the score stays the paper's (cart within 0.2 m of β and pole within
    /// 0.05 rad over samples 151–251), and the data controller still holds β.
    #[serde(default)]
    pub rule: Option<String>,
    /// Initial-state box `[lo, hi]` per state (default p ∈ [−1, 1], v, θ, ω ∈ [−0.1, 0.1]).
    #[serde(default)]
    pub initial: Option<([f64; 4], [f64; 4])>,
    /// Trajectories of this plant (default the config's `trajectories`).
    #[serde(default)]
    pub trajectories: Option<usize>,
    /// Link parameters of this plant's channel (default the config's `link`; its mean SNR comes
    /// from the grid unless `snr_db` is given).
    #[serde(default)]
    pub link: Option<LinkParams>,
    /// A mean link SNR (dB) of this plant's own, whatever the grid's (default none: the grid's).
    #[serde(default)]
    pub snr_db: Option<f64>,
}

fn default_gravity() -> f64 {
    9.81
}

fn default_epsilon() -> f64 {
    0.2
}

/// The signals a plant's rule may use, in state order.
pub const RULE_SIGNALS: [&str; 4] = ["p", "v", "theta", "omega"];

/// System id of the first user-defined plant (paper systems are 1..=5).
pub const PLANT_ID_BASE: u8 = 101;

impl PlantSpec {
    /// The plant as a scenario with system id `id`; `index` names it in errors.
    pub fn scenario(&self, index: usize, id: u8) -> Result<Scenario> {
        let bad = |field, reason: &str| Error::InvalidPlant { index, field, reason: reason.into() };
        for (field, v) in [
            ("pole_mass", self.pole_mass),
            ("cart_mass", self.cart_mass),
            ("pole_length", self.pole_length),
            ("gravity", self.gravity),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, "must be finite and > 0"));
            }
        }
        for (field, v) in [
            ("cart_friction", self.cart_friction),
            ("pivot_friction", self.pivot_friction),
            ("epsilon", self.epsilon),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, "must be finite and >= 0"));
            }
        }
        if !(self.beta.is_finite() && self.beta.abs() <= 20.0) {
            return Err(bad(
                "beta",
                "must be finite with |beta| <= 20 m (a target the cart can reach in an episode)",
            ));
        }
        if self.trajectories.is_some_and(|n| !(10..=100_000).contains(&n)) {
            return Err(bad("trajectories", "must be in 10..=100000"));
        }
        if let Some(l) = &self.link {
            l.validate().map_err(|e| bad("link", &e.to_string()))?;
        }
        if self.snr_db.is_some_and(|s| !(s.is_finite() && (-100.0..=200.0).contains(&s))) {
            return Err(bad("snr_db", "must be in [-100, 200] dB"));
        }
        let rule = match &self.rule {
            Some(text) => {
                let f = slk_stl::parse(text).map_err(|e| bad("rule", &e.to_string()))?;
                // Every signal must be one of the state's: a monitor over them accepts it.
                slk_stl::Monitor::new(&f, &RULE_SIGNALS, &slk_stl::Params::new())
                    .map_err(|e| bad("rule", &format!("{e} (signals: p, v, theta, omega)")))?;
                Some(f)
            }
            None => None,
        };
        let spec = slk_sim::CartPoleParamsSpec {
            pole_mass: self.pole_mass,
            cart_mass: self.cart_mass,
            length: self.pole_length,
            gravity: self.gravity,
            cart_friction: self.cart_friction,
            pivot_friction: self.pivot_friction,
        };
        let params = slk_sim::CartPoleParams::try_from(spec).map_err(|e| bad("pole_mass", &e.to_string()))?;
        let mut s = Scenario::new(slk_sim::System { id, params, beta: self.beta });
        s.epsilon = self.epsilon;
        if let Some((lo, hi)) = self.initial {
            s.initial = slk_sim::InitialStateBox { lo, hi };
        }
        s.validate().map_err(|e| bad("initial", &e.to_string()))?;
        // The rule is read from the episode's start: its window must lie within the episode.
        if let Some(f) = &rule
            && f.horizon() > s.steps as u64
        {
            return Err(bad(
                "rule",
                &format!(
                    "reads up to sample {}, past the episode's last sample {} (windows must end by {})",
                    f.horizon(),
                    s.steps,
                    s.steps
                ),
            ));
        }
        // The rule follower must exist (its LQR design needs a stabilisable plant).
        s.rule_follower().map_err(|e| {
            bad("pole_mass, cart_mass, pole_length", &format!("no rule-following LQR for this plant: {e}"))
        })?;
        Ok(s)
    }
}

/// The whole experiment; defaults are the paper's set-up with the converged training preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Training preset whose values the `dsk` and `lsk` fields start from (default
    /// converged); fields the config gives override it.
    pub preset: Preset,
    /// Systems of the paper to run (default 1–5).
    pub systems: Vec<u8>,
    /// User-defined plants run after them (default none); plant i has id 101 + i.
    pub plants: Vec<PlantSpec>,
    /// The reference system of phase 1 (default 1): a paper id among `systems` or a plant's
    /// id 101 + i.
    pub reference: u8,
    /// Latent dimensions d (default 2 and 4).
    pub latent_dims: Vec<usize>,
    /// Mean link SNRs in dB (default 5 and 15).
    pub snr_db: Vec<f64>,
    /// Seeds (default 0–4).
    pub seeds: Vec<u64>,
    /// Weights of the goal-oriented loss L5 (default 0, the paper, and 10).
    pub goal_weights: Vec<f64>,
    /// Trajectories per system for phase 1 and the baselines (default 100).
    pub trajectories: usize,
    /// Share of `trajectories` that phase 2 gets per target system (default 0.1).
    pub adapt_fraction: f64,
    /// Prediction depths of the NRMSE tables (default 1, 10, 50).
    pub depths: Vec<usize>,
    /// Worker threads over the grid; 0 is one per core (default 0).
    pub threads: usize,
    /// Which units' episodes are recorded and written as MCAP (default the first unit's).
    pub mcap: McapEpisodes,
    /// Shares of the target's data for the data-efficiency curves, e.g. [0.05, 0.1, 0.2, 0.5]
    /// (`--efficiency`), each rounded to whole trajectories (at least 1); empty (default):
    /// none beyond `efficiency_trajectories` (docs/protocol.md#data-efficiency).
    pub efficiency: Vec<f64>,
    /// Whole trajectories of the target's data for the same curves, before the shares, e.g.
    /// [1, 2, 4] (`--efficiency`); empty (default): none.
    pub efficiency_trajectories: Vec<usize>,
    /// Moves Δ (m) of the rule's target at run time, without retraining, for the moving-goal
    /// evaluation of the proposed models in the L5 > 0 cells (default −1, −0.5, +0.5, +1;
    /// empty: none; docs/control.md#goals-that-move).
    pub goal_moves: Vec<f64>,
    /// The grid's SNRs (dB) at which the moving-goal evaluation runs (default 15).
    pub goal_moves_snr_db: Vec<f64>,
    /// Phase 1 and baselines (latent_dim, seed and weights.goal come from the grid).
    pub dsk: DskConfig,
    /// Phase 2 and the logic loss (seed and weights.goal come from the grid).
    pub lsk: LskConfig,
    /// Closed loop (seed comes from the grid).
    pub control: ControlConfig,
    /// The link (mean_snr_db comes from the grid).
    pub link: LinkParams,
    /// The fleet on one shared cell (`slk-train fleet`; docs/fleet.md).
    pub fleet: crate::experiment::FleetConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            preset: Preset::Converged,
            systems: vec![1, 2, 3, 4, 5],
            plants: Vec::new(),
            reference: 1,
            latent_dims: vec![2, 4],
            snr_db: vec![5.0, 15.0],
            seeds: vec![0, 1, 2, 3, 4],
            goal_weights: vec![0.0, 10.0],
            trajectories: 100,
            adapt_fraction: 0.1,
            depths: vec![1, 10, 50],
            threads: 0,
            mcap: McapEpisodes::First,
            efficiency: Vec::new(),
            efficiency_trajectories: Vec::new(),
            goal_moves: vec![-1.0, -0.5, 0.5, 1.0],
            goal_moves_snr_db: vec![15.0],
            dsk: DskConfig::default(),
            lsk: LskConfig::default(),
            control: ControlConfig::default(),
            link: LinkParams::default(),
            fleet: crate::experiment::FleetConfig::default(),
        }
    }
}

impl Config {
    /// The `--quick` set-up: one seed, d = 2, 15 dB, 40 trajectories per system, 20 epochs, 4
    /// episodes; L5 at 0 and 10 so the report keeps its shape.
    pub fn quick() -> Config {
        let mut c = Config {
            latent_dims: vec![2],
            snr_db: vec![15.0],
            seeds: vec![0],
            trajectories: 40,
            adapt_fraction: 0.25,
            ..Config::default()
        };
        c.dsk.max_epochs = 20;
        c.lsk.max_epochs = 20;
        c.control.episodes = 4;
        c
    }

    /// The `slk-train fleet --quick` set-up: the quick training of [`Config::quick`], fleets of 4
    /// and 8 plants, one seed.
    pub fn fleet_quick() -> Config {
        let mut c = Config::quick();
        c.fleet.sizes = vec![4, 8];
        c.fleet.seeds = vec![0];
        c
    }

    /// The defaults of a preset.
    pub fn preset(preset: Preset) -> Config {
        match preset {
            Preset::Converged => Config::default(),
            Preset::Plateau => {
                let dsk = DskConfig::default().with_budget(slk_model::train::Budget::PLATEAU);
                let lsk = LskConfig::default().with_budget(slk_model::train::Budget::PLATEAU_PHASE2);
                Config { preset, dsk, lsk, ..Config::default() }
            }
            Preset::Paper => {
                let dsk = DskConfig { restarts: 1, ..DskConfig::paper() };
                Config {
                    preset,
                    dsk,
                    lsk: LskConfig { restarts: 1, ..LskConfig::paper() },
                    ..Config::default()
                }
            }
        }
    }

    /// Parses TOML text (`origin` names it in errors) and validates the result. Fields left
    /// out take the value of the config's `preset`.
    pub fn from_toml(text: &str, origin: &str) -> Result<Config> {
        let file_err =
            |e: &dyn std::fmt::Display| Error::ConfigFile { path: origin.into(), message: e.to_string() };
        // Parsed once on the defaults, for errors with positions and field names ...
        let c: Config = toml::from_str(text).map_err(|e| file_err(&located(text, &e)))?;
        // ... and the given fields laid over the preset's values, so a partial table (an
        // `[dsk.adam]` with only `beta1`) keeps the preset's other fields.
        let given: toml::Table = toml::from_str(text).map_err(|e| file_err(&e))?;
        let mut base = toml::Table::try_from(Config::preset(c.preset)).map_err(|e| file_err(&e))?;
        overlay(&mut base, given);
        let c: Config = base.try_into().map_err(|e| file_err(&e))?;
        c.validate()?;
        Ok(c)
    }

    /// Reads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Config> {
        let text =
            std::fs::read_to_string(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
        Config::from_toml(&text, &path.display().to_string())
    }

    /// The configuration as TOML (without comments).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("every field of the config has a TOML form")
    }

    /// Every system id of the run in order: the paper's, then the plants' (101, 102, …).
    pub fn system_ids(&self) -> Vec<u8> {
        let plants = (0..self.plants.len()).map(|i| PLANT_ID_BASE + i as u8);
        self.systems.iter().copied().chain(plants).collect()
    }

    /// The scenario of system `id` of this run.
    pub fn scenario(&self, id: u8) -> Result<Scenario> {
        match id.checked_sub(PLANT_ID_BASE).map(usize::from) {
            Some(i) if i < self.plants.len() => self.plants[i].scenario(i, id),
            _ => Ok(Scenario::paper(id)?),
        }
    }

    /// The rule of system `id` as STL text (a plant may set its own).
    pub fn rule_of(&self, id: u8, scenario: &Scenario) -> String {
        self.plant(id).and_then(|p| p.rule.clone()).unwrap_or_else(|| scenario.rule_text())
    }

    /// Whether the run computes the data-efficiency curves (any share or trajectory count).
    pub fn efficiency_on(&self) -> bool {
        !self.efficiency.is_empty() || !self.efficiency_trajectories.is_empty()
    }

    /// Trajectories of system `id` (a plant may set its own).
    pub fn trajectories_of(&self, id: u8) -> usize {
        self.plant(id).and_then(|p| p.trajectories).unwrap_or(self.trajectories)
    }

    /// The link of system `id` at the grid's mean SNR `snr_db` (a plant may set its own link
    /// parameters and its own SNR).
    pub fn link_of(&self, id: u8, snr_db: f64) -> LinkParams {
        let plant = self.plant(id);
        let mean_snr_db = plant.and_then(|p| p.snr_db).unwrap_or(snr_db);
        LinkParams { mean_snr_db, ..plant.and_then(|p| p.link).unwrap_or(self.link) }
    }

    fn plant(&self, id: u8) -> Option<&PlantSpec> {
        id.checked_sub(PLANT_ID_BASE).and_then(|i| self.plants.get(usize::from(i)))
    }

    /// Phase-2 trajectories per target system: `adapt_fraction × trajectories`, at least 3.
    pub fn adapt_trajectories(&self) -> usize {
        ((self.adapt_fraction * self.trajectories as f64).round() as usize).max(3)
    }

    /// Checks every field; the error names the first bad one. (Over 80 lines on purpose: one
    /// check per field, in the order the fields are declared.)
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
        if self.systems.is_empty() && self.plants.is_empty() {
            return bad("systems", "must name at least one system (or define `plants`)");
        }
        if self.plants.len() > usize::from(u8::MAX - PLANT_ID_BASE) + 1 {
            return bad("plants", "at most 155 plants");
        }
        let mut names: Vec<&str> = Vec::new();
        for (i, p) in self.plants.iter().enumerate() {
            p.scenario(i, PLANT_ID_BASE + i as u8)?;
            if names.contains(&p.name.as_str()) {
                return Err(Error::InvalidPlant {
                    index: i,
                    field: "name",
                    reason: "names must be distinct".into(),
                });
            }
            names.push(&p.name);
        }
        for (i, s) in self.systems.iter().enumerate() {
            if !(1..=5).contains(s) {
                return bad("systems", "every entry must be a paper system 1..=5");
            }
            if self.systems[..i].contains(s) {
                return bad("systems", "entries must be distinct");
            }
        }
        if !self.system_ids().contains(&self.reference) {
            return bad(
                "reference",
                "must be one of `systems` or a plant's id (101 + its index in `plants`)",
            );
        }
        if self.latent_dims.is_empty()
            || self.latent_dims.iter().any(|d| !(1..=slk_core::layout::MAX_D).contains(d))
        {
            return bad("latent_dims", "must be a non-empty list of values in 1..=16");
        }
        if self.snr_db.is_empty()
            || self.snr_db.iter().any(|s| !(s.is_finite() && (-100.0..=200.0).contains(s)))
        {
            return bad("snr_db", "must be a non-empty list of values in [-100, 200] dB");
        }
        if self.seeds.is_empty() {
            return bad("seeds", "must name at least one seed");
        }
        if self.goal_weights.is_empty() || self.goal_weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return bad("goal_weights", "must be a non-empty list of finite values >= 0");
        }
        if !(10..=100_000).contains(&self.trajectories) {
            return bad("trajectories", "must be in 10..=100000");
        }
        if !(self.adapt_fraction > 0.0 && self.adapt_fraction <= 1.0) {
            return bad("adapt_fraction", "must be in (0, 1]");
        }
        if self.depths.is_empty() || self.depths.iter().any(|d| !(1..=250).contains(d)) {
            return bad("depths", "must be a non-empty list of values in 1..=250");
        }
        if self.goal_moves.len() > 16 || self.goal_moves.iter().any(|d| !(d.is_finite() && d.abs() <= 10.0)) {
            return bad("goal_moves", "must be at most 16 moves, each in [-10, 10] m");
        }
        if self.goal_moves_snr_db.len() > 16 || self.goal_moves_snr_db.iter().any(|s| !s.is_finite()) {
            return bad("goal_moves_snr_db", "must be at most 16 finite SNRs");
        }
        if self.efficiency.len() > 20 || self.efficiency.iter().any(|f| !(*f > 0.0 && *f <= 1.0)) {
            return bad("efficiency", "must be at most 20 shares, each in (0, 1]");
        }
        if self.efficiency_trajectories.len() > 20
            || self.efficiency_trajectories.iter().any(|&k| k == 0 || k > self.trajectories)
        {
            return bad("efficiency_trajectories", "must be at most 20 counts, each in 1..=`trajectories`");
        }
        if self.threads > MAX_THREADS {
            return bad("threads", "must be <= 256");
        }
        let d = DskConfig::default();
        if self.dsk.latent_dim != d.latent_dim {
            return bad("dsk.latent_dim", "is set by `latent_dims`; leave it out");
        }
        if self.dsk.seed != d.seed || self.lsk.seed != 0 || self.control.seed != 0 {
            return bad("dsk.seed/lsk.seed/control.seed", "are set by `seeds`; leave them out");
        }
        if self.dsk.weights.goal != 0.0 || self.lsk.weights.goal != 0.0 {
            return bad("dsk.weights.goal/lsk.weights.goal", "are set by `goal_weights`; leave them out");
        }
        if self.link.mean_snr_db != LinkParams::default().mean_snr_db {
            return bad("link.mean_snr_db", "is set by `snr_db`; leave it out");
        }
        self.dsk.validate()?;
        self.lsk.validate()?;
        self.control.validate()?;
        self.link.validate().map_err(|e| Error::InvalidConfig { field: "link", reason: e.to_string() })?;
        self.check_data_feasible()
    }

    /// Checks that every plant of `plants` can be held by its own data controller (the LQR of
    /// its linearisation at β, which every data set and reference episode uses): on trial
    /// episodes from the plant's own starts, without exploration. A plant it cannot hold (a β
    /// of 10 m with the paper's pole: the pole falls and the cart ends kilometres away) would
    /// train on nothing but crashes and score every controller against a reference of 0.
    fn check_plants_hold(&self) -> Result<()> {
        const TRIALS: u64 = 3;
        for (index, spec) in self.plants.iter().enumerate() {
            let id = PLANT_ID_BASE + index as u8;
            let scenario = self.scenario(id)?;
            let rf = scenario.rule_follower()?;
            let (mut held, mut theta, mut off) = (0, 0.0f64, 0.0f64);
            for e in 0..TRIALS {
                let mut rng = Stream::Episode { system: id, index: e }.rng(self.control.seed);
                let x0 = scenario.initial.sample(&mut rng);
                match rf.episode(x0, false, &mut rng) {
                    Ok(t) => {
                        if scenario.score.score(&t.states, scenario.system.beta) > 0.0 {
                            held += 1;
                        }
                        for x in &t.states {
                            theta = theta.max(x[2].abs());
                            off = off.max((x[0] - scenario.system.beta).abs());
                        }
                    }
                    Err(_) => theta = f64::INFINITY,
                }
            }
            if held == 0 {
                let what = if theta.is_finite() {
                    format!("the pole reaches |θ| = {theta:.2} rad and the cart {off:.3e} m from β")
                } else {
                    "the state leaves the finite numbers".to_string()
                };
                return Err(Error::InvalidPlant {
                    index,
                    field: "beta",
                    reason: format!(
                        "plant `{}`: its data controller (the LQR of its linearisation at β = {} m) holds it in the score window on none of {TRIALS} trial episodes from its starts: {what}; a target this far from the starts needs a smaller `beta`, or a plant (pole_length, cart_mass, pole_mass) the linear law can bring there",
                        spec.name, scenario.system.beta
                    ),
                });
            }
        }
        Ok(())
    }

    /// What can be known before any folder is made: every system's data leaves a validation
    /// trajectory, phase 2's share does too, and at every SNR of the grid enough packets arrive
    /// for phase 2's validation split to hold transitions (in expectation, from the link's
    /// closed-form outage).
    fn check_data_feasible(&self) -> Result<()> {
        self.check_plants_hold()?;
        let bad = |field, reason: String| Err(Error::InvalidConfig { field, reason });
        let validation = |k: usize| {
            slk_sim::DatasetConfig { trajectories: k, ..Default::default() }.split_sizes().map_or(0, |s| s.1)
        };
        for id in self.system_ids() {
            let n = self.trajectories_of(id);
            if validation(n) == 0 {
                return bad(
                    "trajectories",
                    format!(
                        "system {id}: {n} trajectories leave no validation trajectory (70/15/15 split; at least 4)"
                    ),
                );
            }
            let small = ((self.adapt_fraction * n as f64).round() as usize).max(3);
            let v = if id == self.reference { validation(n) } else { validation(small) };
            if v == 0 {
                return bad(
                    "adapt_fraction",
                    format!(
                        "system {id}: phase 2 gets {small} of its {n} trajectories, which leave no validation trajectory (at least 4: raise `adapt_fraction` or `trajectories`)"
                    ),
                );
            }
            let steps = self.scenario(id)?.steps as f64;
            for &snr in &self.snr_db {
                let link = self.link_of(id, snr);
                let p = 1.0 - slk_channel::Outage::of(&link).probability;
                let expected = p * p * steps * v as f64;
                if expected < 1.0 {
                    // A packet needs an SNR of 2^(R̄/B) − 1: beyond 8 bit/s/Hz (24 dB) the
                    // link's rate, not its SNR, is what makes every packet fail.
                    let spectral = link.target_rate_bps / link.bandwidth_hz;
                    let reason = format!(
                        "system {id} at {} dB: a packet arrives with probability {p:.2e} (it needs an SNR of 2^(target_rate_bps / bandwidth_hz) − 1 = {:.3e} with target_rate_bps = {:e}, bandwidth_hz = {:e}), so its {v} validation trajectories would hold about {expected:.2} transitions: training cannot stop early on them",
                        link.mean_snr_db,
                        (spectral * std::f64::consts::LN_2).exp_m1(),
                        link.target_rate_bps,
                        link.bandwidth_hz
                    );
                    let rate = spectral > 8.0;
                    return match id.checked_sub(PLANT_ID_BASE).map(usize::from) {
                        Some(index) if index < self.plants.len() => Err(Error::InvalidPlant {
                            index,
                            field: if rate { "link.bandwidth_hz" } else { "snr_db" },
                            reason,
                        }),
                        _ => bad(if rate { "link.bandwidth_hz" } else { "snr_db" }, reason),
                    };
                }
            }
        }
        Ok(())
    }
}

/// Most worker threads a run may ask for.
pub const MAX_THREADS: usize = 256;

/// Lays the fields of `top` over `base`, table by table.
/// A TOML error naming the field: where serde can only point at a whole table (a tagged table
/// such as `[dsk.schedule]` is read whole), the message is led by the table's fields whose
/// value is of the type (or is the variant) it complains of.
fn located(text: &str, e: &toml::de::Error) -> String {
    let msg = e.to_string();
    let Some(span) = e.span() else { return msg };
    let Some(path) = table_at(text, span.start) else { return msg };
    let Ok(doc) = text.parse::<toml::Table>() else { return msg };
    let mut table = &doc;
    for key in &path {
        match table.get(key) {
            Some(toml::Value::Table(t)) => table = t,
            _ => return msg,
        }
    }
    let m = e.message();
    let quoted = m.split('`').nth(1);
    let fits = |v: &toml::Value| {
        if let Some(rest) = m.strip_prefix("unknown variant ") {
            return quoted.is_some_and(|q| v.as_str() == Some(q)) && rest.starts_with('`');
        }
        let Some(what) = m.strip_prefix("invalid type: ").or_else(|| m.strip_prefix("invalid value: "))
        else {
            return false;
        };
        match what.split([' ', '`', ',']).next().unwrap_or("") {
            "boolean" => v.is_bool(),
            "integer" => v.is_integer(),
            "floating" => v.is_float(),
            "string" => v.is_str(),
            "sequence" => v.is_array(),
            "map" => v.is_table(),
            _ => false,
        }
    };
    let names: Vec<String> = table
        .iter()
        .filter(|(_, v)| fits(v))
        .map(|(k, _)| format!("`{}`", path.iter().chain([k]).cloned().collect::<Vec<_>>().join(".")))
        .collect();
    if names.is_empty() { msg } else { format!("{}: {msg}", names.join(" or ")) }
}

/// The path of the table whose header (`[a.b]`) or inline value (`key = { … }`) starts at byte
/// `at` of `text`.
fn table_at(text: &str, at: usize) -> Option<Vec<String>> {
    let rest = text.get(at..)?;
    let split = |h: &str| h.split('.').map(|k| k.trim().trim_matches('"').to_string()).collect::<Vec<_>>();
    if rest.starts_with('[') && !rest.starts_with("[[") {
        let header = rest[1..].split(']').next()?;
        return Some(split(header));
    }
    if !rest.starts_with('{') {
        return None;
    }
    // An inline table: its key on its line, under the last header above it.
    let before = &text[..at];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let key = before[line_start..].trim_end().strip_suffix('=')?.trim();
    let header = before[..line_start].lines().rev().find_map(|l| {
        l.trim().strip_prefix('[').filter(|h| !h.starts_with('[')).and_then(|h| h.split(']').next())
    });
    let mut path = header.map(split).unwrap_or_default();
    path.extend(split(key));
    Some(path)
}

fn overlay(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            // A tagged enum of another kind (a schedule) replaces the base's whole.
            (Some(toml::Value::Table(b)), toml::Value::Table(t))
                if t.get("kind").is_none_or(|k| b.get("kind") == Some(k)) =>
            {
                overlay(b, t)
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrong_value_in_a_tagged_table_is_named_by_its_field() {
        let err = |text: &str| Config::from_toml(text, "c.toml").unwrap_err().to_string();
        let e = err("[dsk.schedule]\nkind = \"cosine\"\nmin_lr = false\n");
        assert!(e.contains("`dsk.schedule.min_lr`: "), "{e}");
        let e = err("[link]\nfading = { kind = \"gauss-markov\", rho = \"high\" }\n");
        assert!(e.contains("`link.fading.rho`: "), "{e}");
        let e = err("[lsk.logic_gradient]\nkind = \"smoth\"\n");
        assert!(e.contains("kind = \"smoth\"") && e.contains("unknown variant `smoth`"), "{e}");
        let e = err("[link.quantization]\nkind = \"uniform\"\nbits = 300\nlo = -1.0\nhi = 1.0\n");
        assert!(e.contains("`link.quantization.bits`: "), "{e}");
    }

    #[test]
    fn data_that_cannot_train_is_refused_before_any_folder_naming_the_field() {
        let field = |c: Config| match c.validate() {
            Err(Error::InvalidConfig { field, reason }) => (field, reason),
            other => panic!("{other:?}"),
        };
        let (f, why) = field(Config { snr_db: vec![-10.0], ..Config::quick() });
        assert_eq!(f, "snr_db");
        assert!(why.contains("-10 dB") && why.contains("transitions"), "{why}");
        let (f, why) = field(Config { trajectories: 20, adapt_fraction: 0.1, ..Config::quick() });
        assert_eq!(f, "adapt_fraction");
        assert!(why.contains("phase 2 gets 3 of its 20 trajectories"), "{why}");
        let (f, _) = field(Config { trajectories: 3, ..Config::quick() });
        assert!(f == "trajectories" || f == "adapt_fraction", "{f}");
        // A rate the bandwidth cannot carry is the link's fault, not the SNR's (found by the
        // property tests: a bandwidth of 1e-320 Hz was blamed on `snr_db`).
        let quick = Config::quick();
        let narrow = LinkParams { bandwidth_hz: 1e-320, ..quick.link };
        let (f, why) = field(Config { link: narrow, ..quick.clone() });
        assert_eq!(f, "link.bandwidth_hz");
        assert!(why.contains("bandwidth_hz = 1e-320") && why.contains("needs an SNR"), "{why}");
        // The paper's lowest SNR trains.
        Config { snr_db: vec![5.0], ..Config::quick() }.validate().unwrap();
    }

    #[test]
    fn a_plant_its_own_data_controller_cannot_hold_is_refused_naming_beta() {
        let plant = |beta: f64| {
            format!(
                "[[plants]]\nname = \"far\"\ncart_mass = 1.0\npole_mass = 0.1\npole_length = 0.5\nbeta = {beta:?}\n"
            )
        };
        let e = Config::from_toml(&plant(10.0), "c.toml").unwrap_err().to_string();
        assert!(e.contains("plants[0].beta") && e.contains("none of 3 trial episodes"), "{e}");
        Config::from_toml(&plant(2.0), "c.toml").unwrap();
    }

    #[test]
    fn the_commented_plants_example_is_a_valid_plant() {
        let example: String = DEFAULT_TOML
            .lines()
            .skip_while(|l| *l != "# [[plants]]")
            .take_while(|l| l.starts_with("# "))
            .map(|l| format!("{}\n", &l[2..]))
            .collect();
        assert!(example.starts_with("[[plants]]\nname"), "{example}");
        let c = Config::from_toml(&example, "the example").unwrap();
        assert_eq!(c.plants.len(), 1);
        assert_eq!(
            (c.plants[0].name.as_str(), c.plants[0].beta, c.plants[0].snr_db),
            ("long-pole", 2.0, Some(10.0))
        );
        c.scenario(PLANT_ID_BASE).unwrap();
    }

    #[test]
    fn the_documented_defaults_are_the_defaults() {
        assert_eq!(Config::from_toml(DEFAULT_TOML, "default.toml").unwrap(), Config::default());
        let empty = Config::from_toml("", "empty").unwrap();
        assert_eq!(empty, Config::default());
        Config::quick().validate().unwrap();
        // The plain TOML form reads back to the same config.
        let q = Config::quick();
        assert_eq!(Config::from_toml(&q.to_toml(), "quick").unwrap(), q);
    }

    #[test]
    fn the_paper_preset_is_the_papers_training_and_fields_override_it() {
        let p = Config::from_toml("preset = \"paper\"", "p").unwrap();
        assert_eq!(p, Config::preset(Preset::Paper));
        for (epochs, patience) in [(p.dsk.max_epochs, p.dsk.patience), (p.lsk.max_epochs, p.lsk.patience)] {
            assert_eq!((epochs, patience), (50, 10));
        }
        assert_eq!(p.dsk.schedule, slk_autodiff::optim::Schedule::Constant);
        assert_eq!(p.dsk.min_delta, 0.0);
        assert!(!p.dsk.koopman_refit && !p.lsk.koopman_refit);
        assert_eq!((p.dsk.polish_epochs, p.lsk.polish_epochs), (0, 0));
        use slk_model::StateScale;
        assert_eq!((p.dsk.state_scale, p.lsk.state_scale), (StateScale::PerState, StateScale::PerState));
        let q = Config::from_toml("preset = \"paper\"\n[dsk]\nmax_epochs = 7", "p").unwrap();
        assert_eq!((q.dsk.max_epochs, q.dsk.patience, q.lsk.max_epochs), (7, 10, 50));
        let c = Config::default();
        // The default takes more Adam steps than the paper (epochs × windows / batch size).
        let steps = |epochs: usize, batch: usize| epochs as f64 / batch as f64;
        assert!(steps(c.dsk.max_epochs, c.dsk.batch_size) > steps(p.dsk.max_epochs, p.dsk.batch_size));
        assert!(steps(c.lsk.max_epochs, c.lsk.batch_size) > steps(p.lsk.max_epochs, p.lsk.batch_size));
        assert_eq!((c.dsk.state_scale, c.lsk.state_scale), (StateScale::Auto, StateScale::Auto));
        assert_eq!(StateScale::Auto.resolve(0.0, 2, 4), StateScale::Common);
        assert_eq!(StateScale::Auto.resolve(10.0, 2, 4), StateScale::PerState);
        assert_eq!(StateScale::Auto.resolve(0.0, 4, 4), StateScale::PerState);
        assert_eq!(StateScale::Common.resolve(10.0, 4, 4), StateScale::Common);
        assert!(Config::from_toml("preset = \"fast\"", "p").unwrap_err().to_string().contains("preset"));
    }

    #[test]
    fn the_plateau_preset_is_the_earlier_default_and_partial_tables_keep_the_preset() {
        use slk_autodiff::optim::Schedule;
        let p = Config::from_toml("preset = \"plateau\"", "p").unwrap();
        assert_eq!(p, Config::preset(Preset::Plateau));
        assert_eq!((p.dsk.max_epochs, p.lsk.max_epochs, p.dsk.patience), (400, 1000, 20));
        assert_eq!((p.dsk.schedule, p.lsk.schedule), (Schedule::PLATEAU, Schedule::PLATEAU));
        assert_eq!((p.dsk.adam.lr, p.lsk.adam.lr), (2e-3, 2e-3));
        assert!(p.dsk.koopman_refit && p.dsk.restarts == 3);
        assert_eq!((p.dsk.batch_size, p.lsk.batch_size), (256, 256));
        let c = Config::default();
        assert_eq!((c.dsk.max_epochs, c.lsk.max_epochs), (50, 100));
        assert_eq!((c.dsk.batch_size, c.lsk.batch_size), (64, 64));
        let paper = Config::preset(Preset::Paper);
        assert_eq!((paper.dsk.batch_size, paper.lsk.batch_size, paper.dsk.max_epochs), (256, 256, 50));
        assert_eq!((c.dsk.schedule, c.lsk.schedule), (Schedule::COSINE, Schedule::COSINE));
        assert_eq!((c.dsk.adam.lr, c.lsk.adam.lr), (6e-3, 6e-3));
        // A table that gives one field keeps the preset's others (the rate is the preset's,
        // not the optimiser's own default) ...
        let q = Config::from_toml("[dsk.adam]\nbeta1 = 0.8", "p").unwrap();
        assert_eq!((q.dsk.adam.beta1, q.dsk.adam.lr), (0.8, 6e-3));
        let q = Config::from_toml("preset = \"plateau\"\n[lsk.adam]\nbeta1 = 0.8", "p").unwrap();
        assert_eq!((q.lsk.adam.beta1, q.lsk.adam.lr), (0.8, 2e-3));
        // ... and a schedule of another kind replaces the preset's whole.
        let q = Config::from_toml("[dsk.schedule]\nkind = \"constant\"", "p").unwrap();
        assert_eq!((q.dsk.schedule, q.lsk.schedule), (Schedule::Constant, Schedule::COSINE));
        let q =
            Config::from_toml("preset = \"plateau\"\n[dsk.schedule]\nkind = \"cosine\"\nmin_lr = 0.0", "p")
                .unwrap();
        assert_eq!(q.dsk.schedule, Schedule::Cosine { min_lr: 0.0 });
        let e = Config::from_toml("[dsk.schedule]\nkind = \"cosine\"\nmin_lr = -1.0", "p").unwrap_err();
        assert!(e.to_string().contains("schedule"), "{e}");
    }

    #[test]
    fn a_plant_may_bring_its_own_link_and_snr() {
        let plant =
            "[[plants]]\nname = \"m\"\npole_mass = 1.0\ncart_mass = 4.0\npole_length = 0.5\nbeta = 1.0\n";
        let c = Config::from_toml(&format!("{plant}snr_db = 3.0\n[plants.link]\ndistance_m = 20.0\n"), "p")
            .unwrap();
        let l = c.link_of(101, 15.0);
        assert_eq!((l.mean_snr_db, l.distance_m), (3.0, 20.0));
        assert_eq!(c.link_of(1, 15.0), LinkParams { mean_snr_db: 15.0, ..c.link });
        let e = Config::from_toml(&format!("{plant}snr_db = 1e9\n"), "p").unwrap_err().to_string();
        assert!(e.contains("plants[0].snr_db"), "{e}");
    }

    #[test]
    fn bad_configs_name_the_field() {
        let err = |text: &str| Config::from_toml(text, "x.toml").unwrap_err().to_string();
        let e = err("sytems = [1]");
        assert!(e.contains("sytems") && e.contains("x.toml"), "{e}");
        let e = err("[dsk]\nmax_epoch = 3");
        assert!(e.contains("max_epoch"), "{e}");
        let e = err("systems = [1, 7]");
        assert!(e.contains("`systems`"), "{e}");
        let e = err("reference = 2\nsystems = [1]");
        assert!(e.contains("`reference`"), "{e}");
        let e = err("snr_db = [\"loud\"]");
        assert!(e.contains("snr_db"), "{e}");
        let e = err("[control]\nepisodes = 0");
        assert!(e.contains("episodes"), "{e}");
        let e = err("[dsk]\nlatent_dim = 4");
        assert!(e.contains("dsk.latent_dim"), "{e}");
        let e = err("[link]\ndistance_m = -1.0");
        assert!(e.contains("distance_m"), "{e}");
        let e = Config::load(Path::new("/nonexistent/slk.toml")).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/slk.toml"), "{e}");
    }
}
