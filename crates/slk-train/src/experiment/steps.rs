//! The deployable-model path for one plant at a time: fit the phase-1 model on a reference
//! plant, adapt it to a target plant with a tenth of the target's data, and evaluate a model
//! on a plant beside the floors and in closed loop with each controller.

use std::path::Path;

use serde::{Deserialize, Serialize};
use slk_sim::{Dataset, DatasetConfig, Scenario};

use crate::config::{Config, PLANT_ID_BASE, PlantSpec};
use crate::error::{Error, Result};
use crate::output::read_text;
use slk_loop::{ControlSummary, Controller, Dmdc, latent_predict, nrmse, run_control, state_range};
use slk_model::LossWeights;
use slk_model::train::{
    DskConfig, DskOutcome, LskConfig, LskOutcome, collect_over_link, train_dsk, train_lsk_linked,
};

/// What a step varies; everything else comes from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepSettings {
    /// Latent dimension d (fit only; adapt keeps the model's).
    pub latent_dim: usize,
    /// L5 weight.
    pub goal: f64,
    /// Seed of data, initialisation, shuffling, link and episodes.
    pub seed: u64,
    /// Mean link SNR (dB).
    pub snr_db: f64,
}

/// The plant a step runs on: a paper system id (`"2"`) or a TOML file holding one plant
/// table (the fields of a `[[plants]]` entry at top level).
pub fn plant_of(arg: &str) -> Result<Scenario> {
    if let Ok(id) = arg.parse::<u8>() {
        return Ok(Scenario::paper(id)?);
    }
    let path = Path::new(arg);
    let text = read_text(path)?;
    let spec: PlantSpec = toml::from_str(&text)
        .map_err(|e| Error::ConfigFile { path: path.display().to_string(), message: e.to_string() })?;
    spec.scenario(0, PLANT_ID_BASE)
}

fn data(scenario: &Scenario, s: &StepSettings, trajectories: usize) -> Result<Dataset> {
    Ok(Dataset::generate(scenario, &DatasetConfig { trajectories, ..Default::default() }, s.seed)?)
}

/// Phase 1 on `scenario`'s data (the config's trajectory count) received over the link.
pub fn fit(scenario: &Scenario, cfg: &Config, s: &StepSettings) -> Result<DskOutcome> {
    let link = slk_channel::LinkParams { mean_snr_db: s.snr_db, ..cfg.link };
    let full = collect_over_link(&data(scenario, s, cfg.trajectories)?, &link, 0)?;
    let weights = LossWeights { goal: s.goal, ..cfg.dsk.weights };
    Ok(train_dsk(&DskConfig { latent_dim: s.latent_dim, seed: s.seed, weights, ..cfg.dsk }, &full.dataset)?)
}

/// Phase 2: `reference` (a phase-1 model) adapted to `scenario` with the config's share of its
/// data over the link, the latent rule mined.
pub fn adapt(
    reference: &slk_core::Model,
    scenario: &Scenario,
    cfg: &Config,
    s: &StepSettings,
) -> Result<LskOutcome> {
    let dsk = DskOutcome::from_model(reference)?;
    let link = slk_channel::LinkParams { mean_snr_db: s.snr_db, ..cfg.link };
    let small = collect_over_link(&data(scenario, s, cfg.adapt_trajectories())?, &link, 1)?;
    let weights = LossWeights { goal: s.goal, ..cfg.lsk.weights };
    Ok(train_lsk_linked(&dsk, &small, &LskConfig { seed: s.seed, weights, ..cfg.lsk })?)
}

/// One row of an evaluation's prediction table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictionRow {
    /// `model`, `persistence` or `dmdc`.
    pub method: String,
    /// NRMSE (%) at each of the config's depths.
    pub nrmse: Vec<f64>,
}

/// A model evaluated on one plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// System id.
    pub system: u8,
    /// Mean link SNR (dB).
    pub snr_db: f64,
    /// Prediction depths.
    pub depths: Vec<usize>,
    /// The model beside the persistence and DMDc floors on the plant's test split.
    pub prediction: Vec<PredictionRow>,
    /// Closed loop with the latent MPC and the decoded LQR on the model, and the DMDc-MPC floor.
    pub control: Vec<ControlSummary>,
    /// Closed-loop episodes each controller ran (the bits of `control` are their sum).
    #[serde(default)]
    pub episodes: u64,
}

/// `model` on `scenario`: NRMSE beside the floors (DMDc fitted on the plant's training data
/// over the link) and the closed loop with each controller.
pub fn evaluate(
    model: &slk_core::Model,
    scenario: &Scenario,
    cfg: &Config,
    s: &StepSettings,
) -> Result<Evaluation> {
    let link = slk_channel::LinkParams { mean_snr_db: s.snr_db, ..cfg.link };
    let all = data(scenario, s, cfg.trajectories)?;
    let received = collect_over_link(&all, &link, 0)?;
    let dmdc = Dmdc::fit(&received.dataset.train)?;
    let range = state_range(&all.test);
    let row = |method: &str, f: &dyn Fn(&slk_sim::State, &[f64]) -> slk_sim::State| PredictionRow {
        method: method.into(),
        nrmse: cfg.depths.iter().map(|&d| nrmse(&all.test, d, range, f)).collect(),
    };
    let prediction = vec![
        row("model", &|x, us| latent_predict(model, x, us)),
        row("persistence", &|x, _| *x),
        row("dmdc", &|x, us| dmdc.predict(x, us)),
    ];
    let ccfg = slk_loop::ControlConfig { seed: s.seed, ..cfg.control };
    let mut controllers = crate::experiment::unit::controllers_of(model, None, &dmdc).to_vec();
    controllers.push(Controller::DmdcMpc(&dmdc));
    let control = controllers
        .into_iter()
        .map(|c| run_control(scenario, c, &link, &ccfg))
        .collect::<slk_loop::Result<Vec<_>>>()?;
    Ok(Evaluation {
        system: scenario.system.id,
        snr_db: s.snr_db,
        depths: cfg.depths.clone(),
        prediction,
        control,
        episodes: ccfg.episodes,
    })
}

impl Evaluation {
    /// A short Markdown table of the evaluation.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "system {} at {} dB\n", self.system, self.snr_db);
        let _ = write!(s, "| prediction |");
        for d in &self.depths {
            let _ = write!(s, " NRMSE % at {d} |");
        }
        let _ = writeln!(s, "\n|---|{}", "---|".repeat(self.depths.len()));
        for r in &self.prediction {
            let _ = write!(s, "| {} |", r.method);
            for v in &r.nrmse {
                let _ = write!(s, " {v:.3} |");
            }
            let _ = writeln!(s);
        }
        let _ =
            writeln!(s, "\n| controller | score | reference | uplink kbit / episode |\n|---|---|---|---|");
        for c in &self.control {
            let _ = writeln!(
                s,
                "| {} | {:.3} | {:.3} | {:.1} |",
                crate::output::controller_name(c.controller),
                c.score,
                c.reference_score,
                c.uplink_bits as f64 / 1e3 / self.episodes.max(1) as f64
            );
        }
        s
    }
}
