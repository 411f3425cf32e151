//! The report of docs/protocol.md: the units' results aggregated over seeds (mean ± std) per
//! (d, SNR, L5 weight), the paper's headline ratios as measured, where a method loses to the
//! floors, and every interpretation of the spec; as JSON and as Markdown. The types and
//! [`Report::build`] are here, the aggregation in `aggregate.rs`, the Markdown in `render.rs`
//! (golden files in `tests/golden/` keep the rendering fixed).

mod aggregate;
mod render;

use aggregate::{cell, findings, headline};
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::experiment::{Method, UnitResult};
use slk_autodiff::optim::Schedule;
use slk_loop::ControllerKind;

/// Mean, sample standard deviation and count of one quantity over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Stat {
    /// Mean (non-finite if any value is).
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub std: f64,
    /// Number of values.
    pub n: usize,
}

impl Stat {
    /// The statistics of `v`.
    pub fn of(v: &[f64]) -> Stat {
        let n = v.len();
        if n == 0 {
            return Stat { mean: f64::NAN, std: f64::NAN, n };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let std = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Stat { mean, std, n }
    }

    fn md(&self, digits: usize) -> String {
        if !self.mean.is_finite() {
            return "diverged".into();
        }
        if self.mean.abs() >= 1e5 {
            return format!("{:.1e}", self.mean);
        }
        if self.n > 1 {
            format!("{:.*} ± {:.*}", digits, self.mean, digits, self.std)
        } else {
            format!("{:.*}", digits, self.mean)
        }
    }
}

/// NRMSE of one method on one system, per depth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NrmseStat {
    /// The method.
    pub method: Method,
    /// One entry per depth (percent).
    pub values: Vec<Stat>,
}

/// Uplink cost of one method's training data on one system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleStat {
    /// The method.
    pub method: Method,
    /// State packets sent.
    pub attempted: Stat,
    /// State packets delivered.
    pub delivered: Stat,
    /// Bits sent.
    pub bits: Stat,
}

/// One controller of one method on one system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlStat {
    /// The method.
    pub method: Method,
    /// The controller.
    pub controller: ControllerKind,
    /// Score in [0, 1].
    pub score: Stat,
    /// Reference score (true-model LQR, exact state, perfect link).
    pub reference: Stat,
    /// Uplink bits per episode.
    pub uplink_bits_per_episode: Stat,
    /// Score per transmitted kbit per episode.
    pub score_per_kbit: Stat,
    /// Solver fallbacks summed over seeds.
    pub solver_failures: u64,
    /// Seeds whose latent MPC planned with the stage terminal weight, the model having no
    /// stabilising Riccati solution.
    #[serde(default)]
    pub terminal_fallbacks: usize,
    /// Planned inputs per downlink packet (1: no buffer).
    #[serde(default = "one")]
    pub packet_inputs: usize,
    /// Whether uplink packets carried the acknowledgement bit.
    #[serde(default)]
    pub ack: bool,
    /// Whether the actuator tracked the plan.
    #[serde(default)]
    pub tracking: bool,
    /// Downlink bits per episode.
    #[serde(default)]
    pub downlink_bits_per_episode: Stat,
    /// Closed-loop prediction error at 10 and 20 steps (percent; mean over seeds).
    #[serde(default)]
    pub loop_prediction_error: [Option<Stat>; 2],
}

fn one() -> usize {
    1
}

/// One system in one cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SystemSummary {
    /// Paper system id.
    pub system: u8,
    /// NRMSE per method.
    pub nrmse: Vec<NrmseStat>,
    /// Training-data cost per method.
    pub samples: Vec<SampleStat>,
    /// Closed loop per method and controller.
    pub control: Vec<ControlStat>,
    /// Robustness of the proposed model's latent rule on the test data (mean over seeds).
    pub latent_rule_robustness: Option<Stat>,
    /// Per learned method: K_A's spectral radius over the plant's, the latent MPC's local
    /// closed-loop radius on the true plant, and ‖K_B‖ / ‖J_Ψ B_d‖ (over seeds).
    #[serde(default)]
    pub physics: Vec<PhysicsStat>,
    /// Per learned method, the first seed's training and validation loss per epoch of its last
    /// phase (phase 2 for the proposed method on a target system).
    #[serde(default)]
    pub curves: Vec<(Method, crate::experiment::LossCurve)>,
    /// Per learned method, the epochs of its last phase over seeds.
    #[serde(default)]
    pub epochs: Vec<EpochStat>,
    /// The first seed's mined latent rule (STL text), when one was mined.
    #[serde(default)]
    pub latent_rule: Option<String>,
}

/// How long one learned method's last phase trained on one system, over seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochStat {
    /// The method.
    pub method: Method,
    /// Epochs to the best validation loss (best epoch + 1).
    pub best: Stat,
    /// Epochs run, the polish after the Koopman refit included.
    pub run: Stat,
    /// Seeds whose fit stopped at the phase's epoch cap (still improving within its patience).
    pub at_cap: usize,
}

/// The physical check of one method's models on one system, over seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicsStat {
    /// The method.
    pub method: Method,
    /// ρ(K_A) / ρ(A_d).
    pub radius_ratio: Stat,
    /// ρ(A_d + B_d K_x) of the latent MPC's local gain K_x (< 1: it stabilises the plant).
    pub latent_mpc_radius: Stat,
    /// ‖K_B‖ / ‖J_Ψ B_d‖.
    pub input_gain_ratio: Stat,
}

/// Results of one (d, SNR, L5 weight) over the seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Latent dimension.
    pub latent_dim: usize,
    /// Mean SNR (dB).
    pub snr_db: f64,
    /// L5 weight.
    pub goal: f64,
    /// Seeds aggregated.
    pub seeds: Vec<u64>,
    /// Per system, in config order.
    pub systems: Vec<SystemSummary>,
}

/// One headline ratio of the paper as we measure it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Headline {
    /// What is compared.
    pub quantity: String,
    /// Against which baseline.
    pub baseline: Method,
    /// Ours, percent (`None` where the baseline's value is 0 and the ratio undefined).
    pub ours: Option<f64>,
    /// The paper's, percent (d = 2, 15 dB), if it gives one.
    pub paper: Option<f64>,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The config that produced it.
    pub config: Config,
    /// Prediction depths of the NRMSE entries.
    pub depths: Vec<usize>,
    /// Per (d, SNR, L5 weight).
    pub cells: Vec<Cell>,
    /// The headline ratios from the cell at d = 2, 15 dB, L5 = 0 (or the first cell).
    pub headline: Vec<Headline>,
    /// Where a method loses to a floor, in words.
    pub findings: Vec<String>,
    /// How we read the paper's open points (docs/protocol.md).
    pub interpretations: Vec<String>,
    /// The paper's claims as measured here, at d = 2 and d = 4 (15 dB, L5 = 0), then at d = 2
    /// with the grid's largest L5 weight.
    #[serde(default)]
    pub claims: Vec<crate::output::Claim>,
    /// Per SNR and system, the best proposed configuration against the best floor.
    #[serde(default)]
    pub worth_using: Vec<crate::output::WorthRow>,
    /// The data-efficiency curves, one per cell, when the config asked for them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub efficiency: Vec<crate::output::EfficiencySummary>,
    /// The moving-goal table, when the config asked for it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub moving_goals: Vec<crate::output::GoalRow>,
}

/// The readings of the paper's open points that this experiment implements.
pub const INTERPRETATIONS: &[&str] = &[
    "Multi-step prediction is the true rollout z̃_{k+t} = K_A^t z_k + Σ K_A^{t−1−s} K_B u_{k+s} (the paper's D_B^{k'}).",
    "Losses are means over samples (sums over state components); the paper's weights 0.1 / 0.75 / 0.75 / 0.1 and λ = 1e-6.",
    "The latent rule: s is the first latent component of the one-step predictions; β̃ the median of Ψ(x)[0] over the rule window of the system's training data, ε̃ its 95th-percentile absolute deviation, mined after 3 epochs; L4 = ReLU(−ρ) with the exact sub-gradient.",
    "Training data goes over the link at the run's SNR: a lost state packet is missing data; windows come from the delivered runs, the logic loss sees the original time axis with lost samples held.",
    "Normalisation in phase 2: `proposed` uses the config's reading (default the statistics refitted on the target system's 10 %); the other reading is reported beside it as `proposed-reference` (the reference system's statistics) or `proposed-per-system` (docs/method.md asks to compare both).",
    "State scale (config `dsk.state_scale`, `lsk.state_scale`; default `auto`): one common scale for the four states in fits with a latent narrower than the state (d < 4) and no L5 (the losses weigh the states as the NRMSE does), each state's own standard deviation otherwise (the pole's angle weighs as the cart's position; the controllers and the latent spectrum need it); the paper's preset scales each state by its own (docs/method.md#state-scale).",
    "Phase 2 gets `adapt_fraction` of the trajectories (train and validation split sent; the test split is the clean common one).",
    "Sample complexity counts the state packets each method's training data needed on the uplink; the proposed method's reference-system cost is counted for the reference system only.",
    "The shared baseline pools the received data of every system (normalisation fitted on the pool); with L5 on, each sample's reconstruction error is weighed with its own system's LQR gain, so every L5 cell has both baselines.",
    "DMDc is fitted on the same received data as the individual baseline; persistence needs none.",
    "Latent MPC (beyond docs/control.md): the last predicted state is weighted by the model's Riccati cost-to-go instead of Q_z (config `control.terminal`); with the stage weight the latent MPC lost the unstable plant at N ≤ 20.",
    "Closed loop: the sensor encodes and sends z_k, lost uplink packets are bridged by the model's prediction, a lost command is held; scores use the paper's window and tolerances.",
    "Headline ratios: prediction improvement 1 − mean NRMSE(proposed)/mean NRMSE(baseline) at depth 1 over all systems; sample reduction 1 − Σ proposed/Σ baseline packets over the target systems (and over all); control improvement (score(proposed) − score(baseline))/score(baseline) per controller.",
];

/// Whether `m`'s last phase on `system` is phase 2 (a proposed reading on a target system).
fn is_phase2(config: &Config, system: u8, m: Method) -> bool {
    system != config.reference && m.is_proposed()
}

/// The most epochs `m`'s last phase on `system` can run: its cap, plus the polish when the
/// Koopman refit runs.
fn epoch_cap(config: &Config, system: u8, m: Method) -> usize {
    let (l, d) = (&config.lsk, &config.dsk);
    let (cap, refit, polish) = if is_phase2(config, system, m) {
        (l.max_epochs, l.koopman_refit, l.polish_epochs)
    } else {
        (d.max_epochs, d.koopman_refit, d.polish_epochs)
    };
    cap + if refit { polish } else { 0 }
}

/// The cells the claims are read in, as (d, L5 weight) at 15 dB: the paper's set-up (L5 = 0)
/// at d = 2 and 4, then d = 2 at the grid's largest L5 weight when it is above 0.
fn claim_cells(config: &Config) -> Vec<(usize, f64)> {
    let top = config.goal_weights.iter().copied().fold(0.0, f64::max);
    let mut out = vec![(2, 0.0), (4, 0.0)];
    if top > 0.0 {
        out.push((2, top));
    }
    out
}

fn stat_of<T>(items: &[T], f: impl Fn(&T) -> Option<f64>) -> Stat {
    Stat::of(&items.iter().filter_map(f).collect::<Vec<_>>())
}

impl Report {
    /// Aggregates `units` (as [`crate::experiment::Experiment::run`] returns them) for `config`.
    pub fn build(config: &Config, units: &[UnitResult]) -> Report {
        let mut cells = Vec::new();
        for &d in &config.latent_dims {
            for &snr in &config.snr_db {
                for &goal in &config.goal_weights {
                    let group: Vec<&UnitResult> = units
                        .iter()
                        .filter(|u| u.unit.latent_dim == d && u.unit.snr_db == snr && u.unit.goal == goal)
                        .collect();
                    if group.is_empty() {
                        continue;
                    }
                    cells.push(cell(config, d, snr, goal, &group));
                }
            }
        }
        let head_cell =
            cells.iter().find(|c| c.latent_dim == 2 && c.snr_db == 15.0 && c.goal == 0.0).or(cells.first());
        let mut heads = head_cell.map(|c| headline(config, c)).unwrap_or_default();
        // The same ratios with the goal-oriented loss on, where it was run.
        if let Some(h) = head_cell {
            for c in cells
                .iter()
                .filter(|c| c.latent_dim == h.latent_dim && c.snr_db == h.snr_db && c.goal != h.goal)
            {
                heads.extend(headline(config, c));
            }
        }
        let findings = findings(&cells, &config.depths);
        Report {
            config: config.clone(),
            depths: config.depths.clone(),
            cells,
            headline: heads,
            findings,
            interpretations: INTERPRETATIONS.iter().map(|s| s.to_string()).collect(),
            // The paper's set-up (L5 = 0) at d = 2 and 4, then the goal-oriented cell at d = 2,
            // where the learned controllers hold the plants.
            claims: claim_cells(config)
                .into_iter()
                .flat_map(|(d, goal)| {
                    crate::output::claims(
                        units,
                        config.reference,
                        d,
                        15.0,
                        goal,
                        config.control.packet_inputs,
                    )
                })
                .collect(),
            worth_using: crate::output::worth_using(units),
            efficiency: Vec::new(),
            moving_goals: crate::output::goal_rows(units),
        }
    }
}

/// The paper's one-step NRMSE (%) of a method at depth d, 15 dB, as read off its Fig. 2
/// (docs/protocol.md): proposed ≈ 1.5 / 1 (d = 2 / 4), individual ≈ 1 / 0.5, shared ≈ 9 at d = 2.
pub fn paper_nrmse(method: Method, d: usize) -> Option<f64> {
    match (method, d) {
        (Method::Proposed, 2) => Some(1.5),
        (Method::Proposed, 4) => Some(1.0),
        (Method::Individual, 2) => Some(1.0),
        (Method::Individual, 4) => Some(0.5),
        (Method::Shared, 2) => Some(9.0),
        _ => None,
    }
}

/// The report's name of a controller.
pub fn controller_name(c: ControllerKind) -> &'static str {
    c.name()
}

/// A controller's name in the report's tables: the oracle reference carries the mark † that
/// [`ORACLE_NOTE`] explains.
pub fn controller_label(c: ControllerKind) -> String {
    if c.is_oracle() { format!("{} †", controller_name(c)) } else { controller_name(c).to_string() }
}

/// The footnote of every table that shows the oracle reference.
pub const ORACLE_NOTE: &str = "† `oracle-lqr` is a reference, not a method's controller: the true plant's LQR gain on the decoded estimate. It is left out of every verdict, \"worth using\" row and per-bit comparison.";
