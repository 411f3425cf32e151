//! The report of docs/protocol.md: the units' results aggregated over seeds (mean ± std) per
//! (d, SNR, L5 weight), the paper's headline ratios as measured, where a method loses to the
//! floors, and every interpretation of the spec; as JSON and as Markdown.

use std::fmt::Write as _;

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

/// What a fit at its epoch cap means under `schedule`.
fn at_cap_meaning(schedule: &Schedule) -> &'static str {
    match schedule {
        Schedule::Cosine { .. } => {
            "they ran the whole cosine schedule, the learning rate annealed to its floor"
        }
        _ => "their validation loss was still improving within the patience",
    }
}

/// "(meaning)" of a fit at its cap when both phases' schedules say the same, else the two.
fn at_cap_clause(dsk: &Schedule, lsk: &Schedule) -> String {
    let (d, l) = (at_cap_meaning(dsk), at_cap_meaning(lsk));
    if d == l { format!("({d})") } else { format!("(phase 1 and the baselines: {d}; phase 2: {l})") }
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

    /// Findings as a matrix per SNR: each learned method (rows, per d and L5) against each
    /// floor at each depth, and each latent controller against the DMDc-MPC floor; ✓ where it
    /// beats the floor on every system, else how many systems it beats it on, with the margin.
    /// Score per transmitted bit: each controller of the proposed and individual models beside
    /// the full-state floor, per SNR, d and L5 weight (mean over systems and seeds), so what
    /// sending d latents instead of p = 4 states buys is in one table.
    fn per_bit(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "\n## Score per transmitted bit\n\nThe config's packetised loop (M = {}); mean over systems of the score, the uplink bits an episode spent and the score per uplink kbit; the last column divides the score per kbit by the DMDc-MPC floor's in the same cell (> 1: more control per bit than sending the full state).\n",
            self.config.control.packet_inputs
        );
        let _ = writeln!(
            s,
            "| SNR | d | L5 | method / controller | values per uplink packet | uplink kbit / episode | score | score per kbit | per kbit vs floor |\n|---|---|---|---|---|---|---|---|---|"
        );
        let (m_loop, track) = (self.config.control.packet_inputs, self.config.control.tracking);
        let mean_of = |cell: &Cell, m: Method, k: ControllerKind| -> Option<(f64, f64, f64)> {
            let rows: Vec<&ControlStat> = cell
                .systems
                .iter()
                .filter_map(|sys| {
                    sys.control.iter().find(|c| {
                        c.method == m && c.controller == k && c.packet_inputs == m_loop && c.tracking == track
                    })
                })
                .collect();
            if rows.len() != cell.systems.len() || rows.is_empty() {
                return None;
            }
            let n = rows.len() as f64;
            let avg = |f: &dyn Fn(&ControlStat) -> f64| rows.iter().map(|c| f(c)).sum::<f64>() / n;
            Some((
                avg(&|c| c.uplink_bits_per_episode.mean / 1e3),
                avg(&|c| c.score.mean),
                avg(&|c| c.score_per_kbit.mean),
            ))
        };
        for cell in &self.cells {
            let floor = mean_of(cell, Method::Dmdc, ControllerKind::DmdcMpc);
            let rows = [
                (Method::Proposed, ControllerKind::LatentMpc),
                (Method::Proposed, ControllerKind::DecodedMpc),
                (Method::Proposed, ControllerKind::DecodedLqr),
                (Method::Individual, ControllerKind::LatentMpc),
                (Method::Individual, ControllerKind::DecodedMpc),
                (Method::Individual, ControllerKind::DecodedLqr),
                (Method::Dmdc, ControllerKind::DmdcMpc),
            ];
            for (m, k) in rows {
                let Some((kbit, score, per)) = mean_of(cell, m, k) else { continue };
                let width = if m == Method::Dmdc { 4 } else { cell.latent_dim };
                let vs = match floor {
                    Some((_, _, f)) if f > 0.0 && m != Method::Dmdc => format!("{:.2}×", per / f),
                    _ if m == Method::Dmdc => "(floor)".to_string(),
                    _ => "—".to_string(),
                };
                let _ = writeln!(
                    s,
                    "| {} dB | {} | {} | {} / {} | {width} | {kbit:.1} | {score:.2} | {per:.4} | {vs} |",
                    cell.snr_db,
                    cell.latent_dim,
                    cell.goal,
                    m.name(),
                    controller_name(k)
                );
            }
        }
        s
    }

    /// The findings matrix: each method against each floor per SNR. (Over 80 lines on purpose:
    /// the prediction columns, then the control columns, of one table.)
    fn findings_matrix(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "\n## Findings: where each method beats the floors\n\nPrediction cells: systems where the method's NRMSE is below the floor's (✓: all), and the margin `floor − method` in NRMSE points (median over systems; positive: the method is better); beyond ±1000 points a rollout diverged and the cell says whose (\"dmdc diverged\": the method wins only because the floor's rollout blew up). Control cells: systems where the controller's score is at least the DMDc-MPC floor's, and the margin in score (fraction of the reference). The config's packetised loop.\n"
        );
        let mut snrs: Vec<f64> = self.cells.iter().map(|c| c.snr_db).collect();
        snrs.sort_by(f64::total_cmp);
        snrs.dedup();
        let (m_in, ack, track) =
            (self.config.control.packet_inputs, self.config.control.ack, self.config.control.tracking);
        for snr in snrs {
            let _ = writeln!(s, "### {snr} dB\n");
            let _ = write!(s, "| d | L5 | method |");
            for floor in ["persistence", "dmdc"] {
                for d in &self.depths {
                    let _ = write!(s, " vs {floor} @{d} |");
                }
            }
            let _ = writeln!(s, " latent-mpc vs floor | decoded-mpc vs floor | decoded-lqr vs floor |");
            let _ = writeln!(s, "|---|---|---|{}---|---|---|", "---|".repeat(2 * self.depths.len()));
            for cell in self.cells.iter().filter(|c| c.snr_db == snr) {
                let n = cell.systems.len();
                for m in [
                    Method::Proposed,
                    Method::ProposedPerSystem,
                    Method::ProposedReference,
                    Method::Individual,
                    Method::Shared,
                ] {
                    if !cell.systems[0].nrmse.iter().any(|x| x.method == m) {
                        continue;
                    }
                    let _ = write!(s, "| {} | {} | {} |", cell.latent_dim, cell.goal, m.name());
                    // Beyond ±1000 points a rollout diverged: the cell says whose, not ✓.
                    let mark = |wins: usize, mut margins: Vec<f64>, floor: &str| {
                        let head = if wins == n { "✓".to_string() } else { format!("{wins}/{n}") };
                        margins.sort_by(f64::total_cmp);
                        let m = margins.get(margins.len() / 2).copied().unwrap_or(f64::NAN);
                        if m >= 1e3 {
                            format!(" {floor} diverged ({wins}/{n} below it) |")
                        } else if m <= -1e3 {
                            " diverged |".to_string()
                        } else {
                            format!(" {head} ({m:+.2}) |")
                        }
                    };
                    for floor in [Method::Persistence, Method::Dmdc] {
                        for di in 0..self.depths.len() {
                            let pairs: Vec<(f64, f64)> = cell
                                .systems
                                .iter()
                                .filter_map(|sys| {
                                    let get = |m| {
                                        sys.nrmse.iter().find(|x| x.method == m).map(|x| x.values[di].mean)
                                    };
                                    Some((get(m)?, get(floor)?))
                                })
                                .collect();
                            let wins = pairs.iter().filter(|(a, b)| a < b).count();
                            s += &mark(wins, pairs.iter().map(|(a, b)| b - a).collect(), floor.name());
                        }
                    }
                    for kind in ControllerKind::LEARNED {
                        let pairs: Vec<(f64, f64)> = cell
                            .systems
                            .iter()
                            .filter_map(|sys| {
                                let find = |m: Method, k: ControllerKind| {
                                    sys.control.iter().find(|c| {
                                        c.method == m
                                            && c.controller == k
                                            && c.packet_inputs == m_in
                                            && c.ack == ack
                                            && c.tracking == track
                                    })
                                };
                                let (a, f) = (find(m, kind)?, find(Method::Dmdc, ControllerKind::DmdcMpc)?);
                                let rel = |c: &ControlStat| {
                                    if c.reference.mean > 0.0 { c.score.mean / c.reference.mean } else { 0.0 }
                                };
                                Some((rel(a), rel(f)))
                            })
                            .collect();
                        let wins = pairs.iter().filter(|(a, f)| a >= f).count();
                        s += &mark(wins, pairs.iter().map(|(a, f)| a - f).collect(), "dmdc-mpc");
                    }
                    let _ = writeln!(s);
                }
            }
            let _ = writeln!(s);
        }
        s
    }

    /// The one-paragraph answer: where the proposed method matches the full-state floor, at
    /// what uplink cost, from the "worth using" rows.
    fn answer(&self) -> String {
        let rows = &self.worth_using;
        if rows.is_empty() {
            return String::new();
        }
        let held: Vec<&crate::output::WorthRow> =
            rows.iter().filter(|w| w.best_score >= w.floor_score - crate::output::WORTH_MARGIN).collect();
        let range = |v: &mut dyn Iterator<Item = f64>| {
            v.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)))
        };
        let mut s = String::from("**In short.** ");
        if held.is_empty() {
            let _ = write!(
                s,
                "no configuration of the proposed method comes within {} of the full-state DMDc floor on any (SNR, system) pair; see the table below.",
                crate::output::WORTH_MARGIN
            );
        } else {
            let (k_lo, k_hi) = range(&mut held.iter().map(|w| w.kbit.0));
            let (f_lo, f_hi) = range(&mut held.iter().map(|w| w.kbit.1));
            let (s_lo, s_hi) = range(&mut held.iter().map(|w| w.best_score));
            let (r_lo, r_hi) =
                range(&mut held.iter().map(|w| (w.best_score / w.kbit.0) / (w.floor_score / w.kbit.1)));
            let kbit = |lo: f64, hi: f64| {
                if (hi - lo).abs() < 0.05 { format!("{lo:.1}") } else { format!("{lo:.1}–{hi:.1}") }
            };
            let _ = write!(
                s,
                "The proposed method, with controllers learned only from data that crossed the link, matches or beats the full-state DMDc floor (within {}) on {} of {} (SNR, system) pairs, at {} kbit of uplink an episode against the floor's {}: {:.2}–{:.2} of the reference, {:.2}–{:.2}× the floor's score per kbit.",
                crate::output::WORTH_MARGIN,
                held.len(),
                rows.len(),
                kbit(k_lo, k_hi),
                kbit(f_lo, f_hi),
                s_lo,
                s_hi,
                r_lo,
                r_hi
            );
            // The cells of the cheapest configurations ("d = 2, L5 = 10" of the row's label).
            let mut cells: Vec<String> =
                held.iter().map(|w| w.best.split(", ").take(2).collect::<Vec<_>>().join(", ")).collect();
            cells.sort();
            cells.dedup();
            let _ = write!(s, " The cheapest such configurations are in the cells {}.", cells.join("; "));
            let missed: Vec<String> = rows
                .iter()
                .filter(|w| w.best_score < w.floor_score - crate::output::WORTH_MARGIN)
                .map(|w| {
                    format!(
                        "system {} at {} dB ({:.2} against {:.2})",
                        w.system, w.snr_db, w.best_score, w.floor_score
                    )
                })
                .collect();
            if !missed.is_empty() {
                let _ = write!(s, " It loses to the floor on {}.", missed.join(", "));
            }
        }
        let _ = writeln!(s, " Each pair's configuration is in \"Where the method is worth using\" below.\n");
        s
    }

    /// The first screen: the one-paragraph answer, the claims with verdicts and where the
    /// method is worth using.
    fn first_screen(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "## Does the method work here?
"
        );
        s += &self.answer();
        let _ = writeln!(
            s,
            "Training preset `{}`. The paper's claims as it states them (the sample reduction against the individual models, Baseline 1; the prediction and control gains against the shared model, Baseline 2; \"comparable to Baseline 1\" read as docs/protocol.md#claims says), ours as mean ± std over seeds, the other baseline's reading beside:
",
            self.config.preset.name()
        );
        let _ = writeln!(s, "| claim | paper | ours | verdict | why |\n|---|---|---|---|---|");
        for c in &self.claims {
            let ours = c.ours.map_or("undefined".to_string(), |o| {
                if c.unit == "%" {
                    format!("{:.1} ± {:.1} %", o.mean, o.std)
                } else {
                    format!("{:.2} ± {:.2} {}", o.mean, o.std, c.unit)
                }
            });
            let paper = c.paper.map_or("comparable".to_string(), |p| format!("{p:.2} %"));
            let _ =
                writeln!(s, "| {} | {paper} | {ours} | **{}** | {} |", c.claim, c.verdict.words(), c.reason);
        }
        let _ = writeln!(
            s,
            "\n### Where the method is worth using\n\nPer SNR and system, the proposed method's configuration with the fewest uplink bits among those within 0.05 of its best score (a fraction of the reference; only controllers learned from data that crossed the link), against the best full-state floor (DMDc MPC). \"holds\" where it matches the floor within 0.05 or beats it; \"per kbit\" is its score per uplink kbit over the floor's.\n"
        );
        let _ = writeln!(
            s,
            "| SNR | system | cheapest proposed configuration within 0.05 of its best | score | floor | uplink kbit / episode (ours / floor) | per kbit vs floor | holds |\n|---|---|---|---|---|---|---|---|"
        );
        for w in &self.worth_using {
            let mark = if w.best_score >= w.floor_score - 0.05 { "✓" } else { "✗" };
            let per = match (w.kbit.0 > 0.0, w.kbit.1 > 0.0 && w.floor_score > 0.0) {
                (true, true) => format!("{:.2}×", (w.best_score / w.kbit.0) / (w.floor_score / w.kbit.1)),
                _ => "—".to_string(),
            };
            let _ = writeln!(
                s,
                "| {} dB | {} | {} | {:.2} | {:.2} | {:.1} / {:.1} | {per} | {mark} |",
                w.snr_db, w.system, w.best, w.best_score, w.floor_score, w.kbit.0, w.kbit.1
            );
        }
        let head = self
            .cells
            .iter()
            .find(|c| c.latent_dim == 2 && c.snr_db == 15.0 && c.goal == 0.0)
            .or(self.cells.first());
        if let Some(c) = head {
            let tag = format!("d{}_snr{}_goal{}", c.latent_dim, c.snr_db, c.goal);
            let first = crate::experiment::units(&self.config).first().map(|u| u.name()).unwrap_or_default();
            let _ = writeln!(
                s,
                "\nFigures (with the `plots` feature) of the headline cell d = {}, {} dB, L5 = {}: [Fig. 2, NRMSE](plots/nrmse_{tag}.png) (the paper's values dashed), [Fig. 3, samples](plots/samples_{tag}.png), [Fig. 4, scores](plots/control_{tag}.png); of the first unit: [training curves](plots/training_{first}.png) and the episodes `plots/episode_system<id>.png` (e.g. [system 1](plots/episode_system1.png)). Every other cell has its `plots/<figure>_<cell>.png`.\n",
                c.latent_dim, c.snr_db, c.goal
            );
        }
        s
    }

    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let c = &self.config;
        let _ = writeln!(s, "# slk-train report\n");
        let _ = writeln!(
            s,
            "Systems {:?}{} (reference {}), d ∈ {:?}, SNR ∈ {:?} dB, seeds {:?}, L5 weights {:?}; {} trajectories per system, phase 2 on {}; {} closed-loop episodes per controller. Values are mean ± std over seeds (the run's timings are in `timings/`).\n",
            c.systems,
            c.plants
                .iter()
                .enumerate()
                .map(|(i, p)| format!(", plant {} = `{}`", crate::config::PLANT_ID_BASE as usize + i, p.name))
                .collect::<String>(),
            c.reference,
            c.latent_dims,
            c.snr_db,
            c.seeds,
            c.goal_weights,
            c.trajectories,
            c.adapt_trajectories(),
            c.control.episodes,
        );
        s += &self.first_screen();
        s += &crate::output::render_goals(&self.moving_goals);
        let _ = writeln!(s, "## Headline ratios (d = 2, 15 dB; L5 = 0 is the paper's set-up)\n");
        let _ = writeln!(s, "| quantity | against | ours | paper |\n|---|---|---|---|");
        for h in &self.headline {
            let paper = h.paper.map_or("—".into(), |p| format!("{p:.2} %"));
            let ours = h.ours.map_or("undefined (baseline scores 0)".into(), |v| format!("{v:.2} %"));
            let _ = writeln!(s, "| {} | {} | {ours} | {} |", h.quantity, h.baseline.name(), paper);
        }
        s += &self.findings_matrix();
        s += &self.per_bit();
        for e in &self.efficiency {
            s += &e.markdown();
        }
        s += &self.goal_side_by_side();
        s += &self.latent_mpc_against_decoded();
        let _ = writeln!(s, "\n## Interpretations of the paper (docs/protocol.md)\n");
        for i in &self.interpretations {
            let _ = writeln!(s, "- {i}");
        }
        let _ = writeln!(
            s,
            "\n## Details\n\nThe per-cell tables (NRMSE at every depth, samples, every controller with its bits and loop error, the physical check, epochs and latent rules) are in [report-details.md](report-details.md)."
        );
        let [[p2_cap, p2_all], [p1_cap, p1_all]] = self.stopped_at_cap();
        if p2_all + p1_all > 0 {
            let clause = at_cap_clause(&self.config.dsk.schedule, &self.config.lsk.schedule);
            let _ = writeln!(
                s,
                "\nTraining lengths: {p2_cap} of {p2_all} phase-2 fits (seed, cell, target system, proposed reading) and {p1_cap} of {p1_all} other fits (phase 1 and the baselines) reached their epoch cap {clause}; the rest stopped after `patience` epochs without a better validation loss (the epochs tables in report-details.md)."
            );
        }
        s
    }

    /// Fits that stopped at their epoch cap, and all fits (over seeds, cells, systems and
    /// learned methods): phase 2 of the proposed readings on target systems, then the rest.
    fn stopped_at_cap(&self) -> [[usize; 2]; 2] {
        let mut n = [[0; 2]; 2];
        for sys in self.cells.iter().flat_map(|c| &c.systems) {
            for e in &sys.epochs {
                let k = usize::from(!is_phase2(&self.config, sys.system, e.method));
                n[k][0] += e.at_cap;
                n[k][1] += e.run.n;
            }
        }
        n
    }

    /// The per-cell tables (the report's appendix, `report-details.md`).
    pub fn details_markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# slk-train report: per-cell details\n");
        let _ = writeln!(
            s,
            "The tables behind [report.md](report.md), one section per (d, SNR, L5 weight); mean ± std over seeds."
        );
        for cell in &self.cells {
            let _ = writeln!(
                s,
                "\n## d = {}, {} dB, L5 weight {} (seeds {:?})\n",
                cell.latent_dim, cell.snr_db, cell.goal, cell.seeds
            );
            s += &self.cell_nrmse(cell);
            s += &cell_samples(cell);
            s += &cell_control(cell);
            s += &cell_physics_and_rules(cell);
            s += &self.cell_epochs(cell);
        }
        s
    }

    /// A cell's training lengths: every learned method's epochs to its best validation loss
    /// and epochs run, against the caps.
    fn cell_epochs(&self, cell: &Cell) -> String {
        let mut s = String::new();
        let methods: Vec<Method> = Method::ALL
            .iter()
            .copied()
            .filter(|m| cell.systems.iter().any(|sys| sys.epochs.iter().any(|e| e.method == *m)))
            .collect();
        if methods.is_empty() {
            return s;
        }
        let (dsk, lsk) = (&self.config.dsk, &self.config.lsk);
        let _ = writeln!(
            s,
            "\n### Training epochs of each learned model's last phase\n\nEpochs to the best validation loss (best epoch + 1), and in brackets the epochs run, the polish after the Koopman refit included; mean ± std over seeds. The proposed models' last phase is phase 2 on a target system and phase 1 on the reference. Caps: phase 1 and the baselines {} epochs (patience {}, polish {}), phase 2 {} (patience {}, polish {}); \"k at cap\": k seeds reached the cap {}.\n",
            dsk.max_epochs,
            dsk.patience,
            dsk.polish_epochs,
            lsk.max_epochs,
            lsk.patience,
            lsk.polish_epochs,
            at_cap_clause(&dsk.schedule, &lsk.schedule),
        );
        s += &system_by_method(cell, &methods, |sys, m| {
            sys.epochs.iter().find(|e| e.method == m).map_or("—".into(), |e| match e.at_cap {
                0 => format!("{} ({})", e.best.md(0), e.run.md(0)),
                k => format!("{} ({}; {k} at cap)", e.best.md(0), e.run.md(0)),
            })
        });
        let rules: Vec<String> = cell
            .systems
            .iter()
            .filter_map(|sys| sys.latent_rule.as_ref().map(|r| format!("system {}: `{r}`", sys.system)))
            .collect();
        if !rules.is_empty() {
            let _ = writeln!(
                s,
                "\nThe mined latent rules of the first seed (s is the first latent component): {}.",
                rules.join("; ")
            );
        }
        s
    }

    /// A cell's NRMSE tables, one per depth (Fig. 2).
    fn cell_nrmse(&self, cell: &Cell) -> String {
        let mut s = String::new();
        let methods: Vec<Method> = Method::ALL
            .iter()
            .copied()
            .filter(|m| cell.systems[0].nrmse.iter().any(|n| n.method == *m))
            .collect();
        for (di, depth) in self.depths.iter().enumerate() {
            let _ = writeln!(s, "### Prediction NRMSE (%), depth {depth} (Fig. 2)\n");
            s += &system_by_method(cell, &methods, |sys, m| {
                let v = sys.nrmse.iter().find(|n| n.method == m).map(|n| n.values[di]);
                v.map_or("—".into(), |v| v.md(3))
            });
            if *depth == 1 {
                let _ = writeln!(
                    s,
                    "\nPaper (15 dB, read off Fig. 2): proposed ≈ 1 % (d = 4) / 1.5 % (d = 2), reference system ≈ 0.2 %; individual ≈ 0.5 % / 1 %; shared ≈ 9 % at d = 2; at 5 dB slightly worse.\n"
                );
            } else {
                let _ = writeln!(s);
            }
        }
        s
    }
}

/// A table of one row per system and one column per method, each entry `entry(system, method)`.
fn system_by_method(
    cell: &Cell,
    methods: &[Method],
    entry: impl Fn(&SystemSummary, Method) -> String,
) -> String {
    let mut s = String::new();
    let _ = write!(s, "| system |");
    for m in methods {
        let _ = write!(s, " {} |", m.name());
    }
    let _ = writeln!(s, "\n|---|{}", "---|".repeat(methods.len()));
    for sys in &cell.systems {
        let _ = write!(s, "| {} |", sys.system);
        for &m in methods {
            let _ = write!(s, " {} |", entry(sys, m));
        }
        let _ = writeln!(s);
    }
    s
}

/// A cell's training samples (Fig. 3) and their reduction against the baselines.
fn cell_samples(cell: &Cell) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "### Training samples over the uplink (Fig. 3): packets sent (delivered)\n");
    let smethods = [Method::Proposed, Method::Individual, Method::Shared, Method::Dmdc];
    // (proposed-per-system uses the proposed method's data; persistence needs none.)
    let _ = writeln!(
        s,
        "| system | proposed | individual | shared | dmdc | reduction vs individual | reduction vs shared |\n|---|---|---|---|---|---|---|"
    );
    for sys in &cell.systems {
        let _ = write!(s, "| {} |", sys.system);
        let get = |m: Method| sys.samples.iter().find(|x| x.method == m);
        for m in smethods {
            let _ = write!(
                s,
                " {} |",
                get(m).map_or("—".into(), |x| format!("{:.0} ({:.0})", x.attempted.mean, x.delivered.mean))
            );
        }
        for b in [Method::Individual, Method::Shared] {
            let r = match (get(Method::Proposed), get(b)) {
                (Some(p), Some(q)) => {
                    format!("{:.2} %", 100.0 * (1.0 - p.attempted.mean / q.attempted.mean))
                }
                _ => "—".into(),
            };
            let _ = write!(s, " {r} |");
        }
        let _ = writeln!(s);
    }
    s
}

/// A cell's closed-loop table (Fig. 4): every controller with its bits and loop error.
fn cell_control(cell: &Cell) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "\n### Closed-loop score (Fig. 4), reference score and score per uplink kbit\n");
    let _ = writeln!(
        s,
        "M is the planned inputs per downlink packet (1: the actuator holds on a loss), ack the uplink acknowledgement bit, track the plant-side tracking of the plan (docs/control.md#tracking); the loop error is the controller's own prediction 10 / 20 steps ahead along the episodes (% of the state range). {ORACLE_NOTE}\n"
    );
    let _ = writeln!(
        s,
        "| system | method | controller | M, ack, track | score | reference | uplink kbit / episode | downlink kbit / episode | score per uplink kbit | loop error 10 / 20 | solver fallbacks (seeds on the stage terminal weight) |\n|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for sys in &cell.systems {
        for cs in &sys.control {
            let kbit = |x: &Stat| Stat { mean: x.mean / 1e3, std: x.std / 1e3, ..*x }.md(2);
            let loop_err = cs
                .loop_prediction_error
                .iter()
                .map(|e| e.map_or("—".to_string(), |e| format!("{:.2}", e.mean)))
                .collect::<Vec<_>>()
                .join(" / ");
            let _ = writeln!(
                s,
                "| {} | {} | {} | {}{} | {} | {} | {} | {} | {} | {} | {} |",
                sys.system,
                cs.method.name(),
                controller_label(cs.controller),
                cs.packet_inputs,
                match (cs.ack, cs.tracking) {
                    (true, true) => ", ack, track",
                    (true, false) => ", ack",
                    (false, true) => ", track",
                    (false, false) => "",
                },
                cs.score.md(3),
                cs.reference.md(3),
                kbit(&cs.uplink_bits_per_episode),
                kbit(&cs.downlink_bits_per_episode),
                cs.score_per_kbit.md(4),
                loop_err,
                if cs.terminal_fallbacks > 0 {
                    format!("{} ({})", cs.solver_failures, cs.terminal_fallbacks)
                } else {
                    cs.solver_failures.to_string()
                }
            );
        }
    }
    s
}

/// A cell's physical check and the mined latent rules' robustness.
fn cell_physics_and_rules(cell: &Cell) -> String {
    let mut s = String::new();
    if cell.systems.iter().any(|s| !s.physics.is_empty()) {
        let _ = writeln!(
            s,
            "\n### Physical check: the latent pair against the plant's linearisation\n\nρ(K_A) / ρ(A_d) (1: the model's unstable pole is the plant's), the latent MPC's local loop on the true plant ρ(A_d + B_d K_x) (< 1: stable near the target), and ‖K_B‖ / ‖J_Ψ B_d‖ (1: the input acts as on the plant).\n"
        );
        let _ = writeln!(
            s,
            "| system | method | ρ(K_A) / ρ(A_d) | latent-MPC local ρ | ‖K_B‖ / ‖J_Ψ B_d‖ |\n|---|---|---|---|---|"
        );
        for sys in &cell.systems {
            for ph in &sys.physics {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} |",
                    sys.system,
                    ph.method.name(),
                    ph.radius_ratio.md(3),
                    ph.latent_mpc_radius.md(3),
                    ph.input_gain_ratio.md(2)
                );
            }
        }
    }
    let rules: Vec<String> = cell
        .systems
        .iter()
        .filter_map(|sys| sys.latent_rule_robustness.map(|r| format!("system {}: {}", sys.system, r.md(4))))
        .collect();
    if !rules.is_empty() {
        let _ = writeln!(
            s,
            "\nLatent rule robustness of the proposed models on the test data: {}.",
            rules.join(", ")
        );
    }
    s
}

impl Report {
    /// The L5 weights side by side (docs/method.md): one-step NRMSE and scores per system, for every
    /// (d, SNR) run with more than one weight.
    fn goal_side_by_side(&self) -> String {
        let mut s = String::new();
        let goals = &self.config.goal_weights;
        if goals.len() < 2 {
            return s;
        }
        let _ = writeln!(s, "\n## The goal-oriented loss L5 side by side\n");
        let _ = writeln!(
            s,
            "Weights {goals:?}; each cell lists the values for the weights in that order (one-step NRMSE in %, scores in [0, 1]).\n"
        );
        for &d in &self.config.latent_dims {
            for &snr in &self.config.snr_db {
                let cells: Vec<&Cell> = goals
                    .iter()
                    .filter_map(|g| {
                        self.cells.iter().find(|c| c.latent_dim == d && c.snr_db == snr && c.goal == *g)
                    })
                    .collect();
                if cells.len() != goals.len() {
                    continue;
                }
                let _ = writeln!(s, "### d = {d}, {snr} dB\n");
                let cols = [
                    (Method::Proposed, None),
                    (Method::Proposed, Some(ControllerKind::LatentMpc)),
                    (Method::Proposed, Some(ControllerKind::DecodedMpc)),
                    (Method::Proposed, Some(ControllerKind::DecodedLqr)),
                    (Method::Individual, None),
                    (Method::Individual, Some(ControllerKind::LatentMpc)),
                    (Method::Individual, Some(ControllerKind::DecodedMpc)),
                    (Method::Individual, Some(ControllerKind::DecodedLqr)),
                ];
                let _ = write!(s, "| system |");
                for (m, k) in cols {
                    let what = k.map_or("NRMSE".to_string(), |k| controller_name(k).to_string());
                    let _ = write!(s, " {} {what} |", m.name());
                }
                let _ = writeln!(s, "\n|---|{}", "---|".repeat(cols.len()));
                for (si, sys) in cells[0].systems.iter().enumerate() {
                    let _ = write!(s, "| {} |", sys.system);
                    for (m, k) in cols {
                        let vals: Vec<String> = cells
                            .iter()
                            .map(|c| {
                                let ss = &c.systems[si];
                                let v = match k {
                                    None => ss.nrmse.iter().find(|n| n.method == m).map(|n| n.values[0].mean),
                                    Some(k) => ss
                                        .control
                                        .iter()
                                        .find(|x| x.method == m && x.controller == k)
                                        .map(|x| x.score.mean),
                                };
                                v.map_or("—".into(), |v| format!("{v:.2}"))
                            })
                            .collect();
                        let _ = write!(s, " {} |", vals.join(" / "));
                    }
                    let _ = writeln!(s);
                }
                let _ = writeln!(s);
            }
        }
        s
    }
}

impl Report {
    /// The proposed models' latent MPC beside the decoded-state LQR on the same models, with
    /// the latent MPC's local loop on the true plant: where the MPC misses and why.
    fn latent_mpc_against_decoded(&self) -> String {
        let mut s = String::new();
        let ctl = &self.config.control;
        let _ = writeln!(
            s,
            "\n## Latent MPC against the decoded LQR on the same models\n\nThe proposed method, the config's loop (M = {}, ack {}, tracking {}); per system the latent MPC's score / the decoded LQR's (fractions of the reference) / the latent MPC's local loop on the true plant ρ(A_d + B_d K_x) (the physical check; < 1 stable, near 1 slow: the cart drifts to its band too late for the score window). A cell where the MPC scores under 0.90 while the decoded LQR holds is marked ✗ (docs/control.md explains the measured causes).\n",
            ctl.packet_inputs, ctl.ack, ctl.tracking
        );
        let systems: Vec<u8> =
            self.cells.first().map(|c| c.systems.iter().map(|s| s.system).collect()).unwrap_or_default();
        let _ = write!(s, "| d | SNR | L5 |");
        for id in &systems {
            let _ = write!(s, " system {id} |");
        }
        let _ = writeln!(s, "\n|---|---|---|{}", "---|".repeat(systems.len()));
        for cell in &self.cells {
            let _ = write!(s, "| {} | {} dB | {} |", cell.latent_dim, cell.snr_db, cell.goal);
            for sys in &cell.systems {
                let rel = |k: ControllerKind| {
                    sys.control
                        .iter()
                        .find(|c| {
                            c.method == Method::Proposed
                                && c.controller == k
                                && c.packet_inputs == ctl.packet_inputs
                                && c.ack == ctl.ack
                                && c.tracking == ctl.tracking
                        })
                        .map(|c| if c.reference.mean > 0.0 { c.score.mean / c.reference.mean } else { 0.0 })
                };
                let rho = sys
                    .physics
                    .iter()
                    .find(|p| p.method == Method::Proposed)
                    .map(|p| p.latent_mpc_radius.mean);
                let (m, l) = (rel(ControllerKind::LatentMpc), rel(ControllerKind::DecodedLqr));
                let f = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.2}"));
                let miss = matches!((m, l), (Some(m), Some(l)) if m < 0.9 && l >= 0.95);
                let _ = write!(s, " {} / {} / {}{} |", f(m), f(l), f(rho), if miss { " ✗" } else { "" });
            }
            let _ = writeln!(s);
        }
        s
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
    match c {
        ControllerKind::LatentMpc => "latent-mpc",
        ControllerKind::DecodedMpc => "decoded-mpc",
        ControllerKind::DecodedLqr => "decoded-lqr",
        ControllerKind::OracleLqr => "oracle-lqr",
        ControllerKind::DmdcMpc => "dmdc-mpc",
    }
}

/// A controller's name in the report's tables: the oracle reference carries the mark † that
/// [`ORACLE_NOTE`] explains.
pub fn controller_label(c: ControllerKind) -> String {
    if c.is_oracle() { format!("{} †", controller_name(c)) } else { controller_name(c).to_string() }
}

/// The footnote of every table that shows the oracle reference.
pub const ORACLE_NOTE: &str = "† `oracle-lqr` is a reference, not a method's controller: the true plant's LQR gain on the decoded estimate. It is left out of every verdict, \"worth using\" row and per-bit comparison.";

/// One cell of the report from its units (one per seed): every table's mean ± std. (Over 80
/// lines on purpose: NRMSE, samples, control, physics, in the order of the tables.)
fn cell(config: &Config, d: usize, snr: f64, goal: f64, group: &[&UnitResult]) -> Cell {
    let mut systems = Vec::new();
    for (si, id) in config.system_ids().into_iter().enumerate() {
        let per: Vec<_> = group.iter().map(|u| &u.systems[si]).collect();
        debug_assert!(per.iter().all(|p| p.system == id));
        let nrmse = Method::ALL
            .iter()
            .filter(|m| per[0].nrmse.iter().any(|n| n.method == **m))
            .map(|&m| NrmseStat {
                method: m,
                values: (0..config.depths.len())
                    .map(|di| {
                        stat_of(&per, |p| {
                            p.nrmse.iter().find(|n| n.method == m).map(|n| n.values[di].unwrap_or(f64::NAN))
                        })
                    })
                    .collect(),
            })
            .collect();
        let samples = per[0]
            .samples
            .iter()
            .map(|&(m, _)| {
                let get = |f: fn(&crate::experiment::Samples) -> u64| {
                    stat_of(&per, |p| p.samples.iter().find(|x| x.0 == m).map(|x| f(&x.1) as f64))
                };
                SampleStat {
                    method: m,
                    attempted: get(|s| s.attempted),
                    delivered: get(|s| s.delivered),
                    bits: get(|s| s.bits),
                }
            })
            .collect();
        let control = per[0]
            .control
            .iter()
            .map(|c0| {
                let find = |p: &&crate::experiment::SystemResult| {
                    p.control
                        .iter()
                        .find(|c| {
                            c.method == c0.method
                                && c.summary.controller == c0.summary.controller
                                && c.summary.packet_inputs == c0.summary.packet_inputs
                                && c.summary.ack == c0.summary.ack
                                && c.summary.tracking == c0.summary.tracking
                        })
                        .cloned()
                };
                let eps = config.control.episodes as f64;
                let cells: Vec<_> = per.iter().filter_map(find).collect();
                ControlStat {
                    method: c0.method,
                    controller: c0.summary.controller,
                    score: stat_of(&cells, |c| Some(c.summary.score)),
                    reference: stat_of(&cells, |c| Some(c.summary.reference_score)),
                    uplink_bits_per_episode: stat_of(&cells, |c| Some(c.summary.uplink_bits as f64 / eps)),
                    score_per_kbit: stat_of(&cells, |c| {
                        Some(c.summary.score / (c.summary.uplink_bits as f64 / eps / 1e3))
                    }),
                    solver_failures: cells.iter().map(|c| c.summary.solver_failures).sum(),
                    terminal_fallbacks: cells.iter().filter(|c| c.summary.terminal_fallback).count(),
                    packet_inputs: c0.summary.packet_inputs,
                    ack: c0.summary.ack,
                    tracking: c0.summary.tracking,
                    downlink_bits_per_episode: stat_of(&cells, |c| {
                        Some(c.summary.downlink_bits as f64 / eps)
                    }),
                    loop_prediction_error: [0, 1].map(|i| {
                        let v: Vec<f64> =
                            cells.iter().filter_map(|c| c.summary.loop_prediction_error[i]).collect();
                        (!v.is_empty()).then(|| Stat::of(&v))
                    }),
                }
            })
            .collect();
        let rob: Vec<f64> = per.iter().filter_map(|p| p.latent_rule_robustness).collect();
        let physics = per[0]
            .physics
            .iter()
            .map(|(m, _)| {
                let get = |f: fn(&slk_loop::LinearCheck) -> f64| {
                    stat_of(&per, |p| p.physics.iter().find(|x| x.0 == *m).map(|x| f(&x.1)))
                };
                PhysicsStat {
                    method: *m,
                    radius_ratio: get(|c| c.model_radius / c.true_radius),
                    latent_mpc_radius: get(|c| c.latent_mpc_radius),
                    input_gain_ratio: get(|c| c.input_gain_ratio),
                }
            })
            .collect();
        systems.push(SystemSummary {
            system: id,
            nrmse,
            samples,
            control,
            latent_rule_robustness: (!rob.is_empty()).then(|| Stat::of(&rob)),
            physics,
            curves: per[0].curves.clone(),
            epochs: per[0]
                .epochs
                .iter()
                .map(|&(m, _)| {
                    let run = |p: &&crate::experiment::SystemResult| {
                        p.curves.iter().find(|x| x.0 == m).map(|x| x.1.validation.len())
                    };
                    let cap = epoch_cap(config, id, m);
                    EpochStat {
                        method: m,
                        best: stat_of(&per, |p| p.epochs.iter().find(|x| x.0 == m).map(|x| x.1 as f64)),
                        run: stat_of(&per, |p| run(p).map(|n| n as f64)),
                        at_cap: per.iter().filter(|p| run(p).is_some_and(|n| n >= cap)).count(),
                    }
                })
                .collect(),
            latent_rule: per[0].latent_rule.clone(),
        });
    }
    Cell { latent_dim: d, snr_db: snr, goal, seeds: group.iter().map(|u| u.unit.seed).collect(), systems }
}

fn nrmse_mean(c: &Cell, m: Method, di: usize) -> Option<f64> {
    let v: Vec<f64> = c
        .systems
        .iter()
        .filter_map(|s| s.nrmse.iter().find(|n| n.method == m).map(|n| n.values[di].mean))
        .collect();
    (v.len() == c.systems.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn headline(config: &Config, c: &Cell) -> Vec<Headline> {
    let mut out = Vec::new();
    for ours in [Method::Proposed, Method::ProposedPerSystem, Method::ProposedReference] {
        if !c.systems[0].nrmse.iter().any(|n| n.method == ours) {
            continue;
        }
        let mut h = headline_of(config, c, ours);
        if c.goal != 0.0 {
            h.iter_mut().for_each(|x| x.quantity = format!("L5 = {}, {}", c.goal, x.quantity));
        }
        out.extend(h);
    }
    out
}

fn headline_of(config: &Config, c: &Cell, ours: Method) -> Vec<Headline> {
    let mut out = Vec::new();
    let p1 = nrmse_mean(c, ours, 0);
    for b in [Method::Individual, Method::Shared] {
        if let (Some(p), Some(q)) = (p1, nrmse_mean(c, b, 0)) {
            out.push(Headline {
                quantity: format!(
                    "{}: prediction improvement (depth 1, mean NRMSE over systems)",
                    ours.name()
                ),
                baseline: b,
                ours: Some(100.0 * (1.0 - p / q)),
                paper: Some(75.78),
            });
        }
        let sum = |m: Method, targets_only: bool| -> Option<f64> {
            let mut t = 0.0;
            for s in &c.systems {
                if targets_only && s.system == config.reference {
                    continue;
                }
                t += s.samples.iter().find(|x| x.method == m)?.attempted.mean;
            }
            Some(t)
        };
        for (targets_only, what) in [(true, "target systems"), (false, "all systems, reference included")] {
            if let (Some(p), Some(q)) = (sum(ours, targets_only), sum(b, targets_only))
                && q > 0.0
            {
                out.push(Headline {
                    quantity: format!("{}: fewer communication samples ({what})", ours.name()),
                    baseline: b,
                    ours: Some(100.0 * (1.0 - p / q)),
                    paper: targets_only.then_some(91.65),
                });
            }
        }
        for kind in ControllerKind::LEARNED {
            let score = |m: Method| -> Option<f64> {
                let v: Vec<f64> = c
                    .systems
                    .iter()
                    .filter_map(|s| {
                        s.control.iter().find(|x| x.method == m && x.controller == kind).map(|x| x.score.mean)
                    })
                    .collect();
                (v.len() == c.systems.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            };
            if let (Some(p), Some(q)) = (score(ours), score(b)) {
                out.push(Headline {
                    quantity: format!(
                        "{}: control improvement, {} (mean score {:.3} vs {:.3})",
                        ours.name(),
                        controller_name(kind),
                        p,
                        q
                    ),
                    baseline: b,
                    ours: (q > 0.0).then(|| 100.0 * (p - q) / q),
                    paper: Some(92.91),
                });
            }
        }
    }
    out
}

fn findings(cells: &[Cell], depths: &[usize]) -> Vec<String> {
    let mut out = Vec::new();
    for c in cells {
        let tag = format!("d = {}, {} dB, L5 = {}", c.latent_dim, c.snr_db, c.goal);
        for m in [
            Method::Proposed,
            Method::ProposedPerSystem,
            Method::ProposedReference,
            Method::Individual,
            Method::Shared,
        ] {
            for floor in [Method::Persistence, Method::Dmdc] {
                let mut parts = Vec::new();
                for (di, depth) in depths.iter().enumerate() {
                    let losing: Vec<String> = c
                        .systems
                        .iter()
                        .filter(|s| {
                            let get =
                                |m: Method| s.nrmse.iter().find(|n| n.method == m).map(|n| n.values[di].mean);
                            match (get(m), get(floor)) {
                                // A diverged (NaN) value loses too.
                                (Some(a), Some(b)) => a.partial_cmp(&b).is_none_or(|o| o.is_gt()),
                                _ => false,
                            }
                        })
                        .map(|s| s.system.to_string())
                        .collect();
                    if losing.len() == c.systems.len() {
                        parts.push(format!("depth {depth} (every system)"));
                    } else if !losing.is_empty() {
                        parts.push(format!("depth {depth} (systems {})", losing.join(", ")));
                    }
                }
                if !parts.is_empty() {
                    out.push(format!(
                        "{tag}: {} predicts worse than {} at {}.",
                        m.name(),
                        floor.name(),
                        parts.join(", ")
                    ));
                }
            }
        }
        for m in [
            Method::Proposed,
            Method::ProposedPerSystem,
            Method::ProposedReference,
            Method::Individual,
            Method::Shared,
        ] {
            for kind in ControllerKind::LEARNED {
                let losing: Vec<String> = c
                    .systems
                    .iter()
                    .filter_map(|s| {
                        let a = s.control.iter().find(|x| x.method == m && x.controller == kind)?;
                        let f = s.control.iter().find(|x| x.controller == ControllerKind::DmdcMpc)?;
                        (a.score.mean < f.score.mean)
                            .then(|| format!("{} ({:.2} vs {:.2})", s.system, a.score.mean, f.score.mean))
                    })
                    .collect();
                if !losing.is_empty() {
                    out.push(format!(
                        "{tag}: {} with {} controls worse than the dmdc-mpc floor on systems {}.",
                        m.name(),
                        controller_name(kind),
                        losing.join(", ")
                    ));
                }
            }
        }
    }
    if out.is_empty() {
        out.push("No method loses to a floor anywhere in this run.".into());
    }
    out
}
