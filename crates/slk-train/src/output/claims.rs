//! The report's first screen: the paper's claims as it states them, with our figure, its spread over seeds
//! and a plain verdict, and where the method is worth using against the best floor.

use serde::{Deserialize, Serialize};

use crate::experiment::{Method, SystemResult, UnitResult};
use crate::output::{Stat, controller_name};
use slk_loop::ControllerKind;

/// How a claim of the paper fares here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Ours reaches the paper's figure (within 10 points) or beats it.
    Holds,
    /// Ours goes the paper's way, but well short of its figure.
    Partly,
    /// Ours does not go the paper's way (or is undefined).
    DoesNot,
    /// Not testable in this cell: every model compared scores (about) 0.
    Untestable,
    /// Both sides at the ceiling: no margin is left to improve by.
    Tie,
}

impl Verdict {
    /// Words for the table.
    pub fn words(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::Partly => "partly",
            Verdict::DoesNot => "does not hold",
            Verdict::Untestable => "cannot be tested here",
            Verdict::Tie => "tie at the ceiling",
        }
    }

    fn of(ours: Option<f64>, paper: f64) -> Verdict {
        match ours {
            Some(v) if v >= paper - 10.0 => Verdict::Holds,
            Some(v) if v > 0.0 => Verdict::Partly,
            _ => Verdict::DoesNot,
        }
    }
}

/// One of the paper's claims as measured here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// The claim, with the baseline and the cell it is read in.
    pub claim: String,
    /// The paper's figure (percent); `None` for a claim it makes in words ("comparable").
    pub paper: Option<f64>,
    /// Ours over seeds (in `unit`; `None` where undefined on every seed).
    pub ours: Option<Stat>,
    /// What `ours` is measured in ("%" a gain over the baseline, or as the claim says).
    pub unit: String,
    /// The verdict.
    pub verdict: Verdict,
    /// One line of why, with the same figure against the other baseline.
    pub reason: String,
}

/// How many times the individual baseline's NRMSE the proposed method's may be and still be
/// "comparable to Baseline 1": 1.5, the paper's own d = 2 figures (about 1.5 % against about
/// 1 %, which it calls comparable; docs/protocol.md#claims).
pub const COMPARABLE_NRMSE: f64 = 1.5;

/// How far below the individual baseline's score (a fraction of the reference) the proposed
/// method's may be and still be "comparable to Baseline 1" in control: [`WORTH_MARGIN`].
pub const COMPARABLE_SCORE: f64 = WORTH_MARGIN;

/// The best configuration of the proposed method on one system at one SNR against the best
/// floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorthRow {
    /// Mean link SNR (dB).
    pub snr_db: f64,
    /// System id.
    pub system: u8,
    /// The best proposed configuration, in words (d, L5, normalisation, controller, M).
    pub best: String,
    /// Its score relative to the reference score (mean over seeds).
    pub best_score: f64,
    /// The DMDc-MPC floor's relative score at its best M.
    pub floor_score: f64,
    /// Uplink kbit per episode of the best configuration and of the floor.
    pub kbit: (f64, f64),
}

fn rel(s: &slk_loop::ControlSummary) -> f64 {
    if s.reference_score > 0.0 { s.score / s.reference_score } else { 0.0 }
}

fn mean_nrmse(sys: &[SystemResult], m: Method) -> Option<f64> {
    let v: Vec<f64> =
        sys.iter().filter_map(|s| s.nrmse.iter().find(|n| n.method == m).and_then(|n| n.values[0])).collect();
    (v.len() == sys.len() && !v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn mean_score(sys: &[SystemResult], m: Method, k: ControllerKind, packet_inputs: usize) -> Option<f64> {
    let v: Vec<f64> = sys
        .iter()
        .filter_map(|s| {
            s.control
                .iter()
                .find(|c| {
                    c.method == m && c.summary.controller == k && c.summary.packet_inputs == packet_inputs
                })
                // (the first such cell: the config's variant, run first)
                .map(|c| rel(&c.summary))
        })
        .collect();
    (v.len() == sys.len() && !v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn stat(v: &[f64]) -> Option<Stat> {
    (!v.is_empty()).then(|| Stat::of(v))
}

/// The best learned controller's mean score of method `m` (the controller with the highest
/// mean over systems; never an oracle).
fn best_score(sys: &[SystemResult], m: Method, packet_inputs: usize) -> Option<f64> {
    LEARNED.iter().filter_map(|&k| mean_score(sys, m, k, packet_inputs)).reduce(f64::max)
}

/// The learned controllers the control claims are read for.
const LEARNED: [ControllerKind; 3] =
    [ControllerKind::DecodedMpc, ControllerKind::DecodedLqr, ControllerKind::LatentMpc];

/// A gain in percent of `ours` over `base` per seed, where `lower` says a lower value is
/// better (NRMSE) and the base is above 0.
fn gains(pairs: &[(f64, f64)], lower: bool) -> Vec<f64> {
    pairs
        .iter()
        .filter(|(_, b)| *b > 0.0)
        .map(|&(o, b)| if lower { 100.0 * (1.0 - o / b) } else { 100.0 * (o - b) / b })
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 }
}

/// "x ± y %" of a gain, or "undefined".
fn pct(s: Option<Stat>) -> String {
    s.map_or("undefined".into(), |s| format!("{:+.1} ± {:.1} %", s.mean, s.std))
}

/// The claims, read in the cell d = `d`, `snr` dB, L5 = `goal` of `units` (`reference` the
/// phase-1 system, left out of the sample count as the paper does): the sample reduction
/// against the individual models (Baseline 1), the prediction and control gains against the
/// shared model (Baseline 2) with the individual reading beside, and "comparable to
/// Baseline 1" in prediction and in control (docs/protocol.md#claims). (Over 80 lines on
/// purpose: the claims one after another, each with its verdict and reason.)
pub fn claims(
    units: &[UnitResult],
    reference: u8,
    d: usize,
    snr: f64,
    goal: f64,
    packet_inputs: usize,
) -> Vec<Claim> {
    let cell: Vec<&UnitResult> = units
        .iter()
        .filter(|u| u.unit.latent_dim == d && u.unit.snr_db == snr && u.unit.goal == goal)
        .collect();
    if cell.is_empty() {
        return Vec::new();
    }
    let at = format!("d = {d}, {snr} dB, L5 = {goal}");
    // Samples: the target systems' uplink packets, proposed against individual.
    let samples: Vec<f64> = cell
        .iter()
        .filter_map(|u| {
            let (mut p, mut i) = (0.0, 0.0);
            for s in u.systems.iter().filter(|s| s.system != reference) {
                let get = |m| s.samples.iter().find(|x| x.0 == m).map(|x| x.1.attempted as f64);
                p += get(Method::Proposed)?;
                i += get(Method::Individual)?;
            }
            (i > 0.0).then(|| 100.0 * (1.0 - p / i))
        })
        .collect();
    let per_seed = |f: &dyn Fn(&[SystemResult], Method) -> Option<f64>, base: Method| -> Vec<(f64, f64)> {
        cell.iter().filter_map(|u| Some((f(&u.systems, Method::Proposed)?, f(&u.systems, base)?))).collect()
    };
    let nrmse_of = |sys: &[SystemResult], m: Method| mean_nrmse(sys, m);
    let ours = stat(&samples);
    let mut out = vec![Claim {
        claim: format!(
            "fewer communication samples than the individual models (Baseline 1; target systems, {at})"
        ),
        paper: Some(91.65),
        verdict: Verdict::of(ours.map(|s| s.mean), 91.65),
        reason: "phase 2 trains on a tenth of the target's data; the ratio is set by the protocol".into(),
        ours,
        unit: "%".into(),
    }];
    // Prediction: against the shared model, the individual reading beside.
    let (shared, individual) = (per_seed(&nrmse_of, Method::Shared), per_seed(&nrmse_of, Method::Individual));
    let ours = stat(&gains(&shared, true));
    let v = Verdict::of(ours.map(|s| s.mean), 75.78);
    out.push(Claim {
        claim: format!(
            "better one-step prediction than the shared model (Baseline 2; mean NRMSE over systems, {at})"
        ),
        paper: Some(75.78),
        verdict: v,
        reason: format!(
            "mean NRMSE {:.2} % against the shared model's {:.2} %; against the individual models {}",
            mean(&shared.iter().map(|p| p.0).collect::<Vec<_>>()),
            mean(&shared.iter().map(|p| p.1).collect::<Vec<_>>()),
            pct(stat(&gains(&individual, true)))
        ),
        ours,
        unit: "%".into(),
    });
    // Control: against the shared model per learned controller, the individual reading beside.
    for k in LEARNED {
        let score_of = |sys: &[SystemResult], m: Method| mean_score(sys, m, k, packet_inputs);
        let (shared, individual) =
            (per_seed(&score_of, Method::Shared), per_seed(&score_of, Method::Individual));
        let ours = stat(&gains(&shared, false));
        let (p, b) = (
            mean(&shared.iter().map(|x| x.0).collect::<Vec<_>>()),
            mean(&shared.iter().map(|x| x.1).collect::<Vec<_>>()),
        );
        // Scores are fractions of the reference: within 0.01 of 0 or of 1 on both sides, the
        // ratio measures nothing.
        let v = if p < 0.01 && b < 0.01 {
            Verdict::Untestable
        } else if p > 0.99 && b > 0.99 {
            Verdict::Tie
        } else if ours.is_none() && p >= 0.01 {
            // The shared model scores 0 on every seed, the proposed above it: better without a
            // ratio; "holds" only where the proposed models hold the plants.
            if p >= 0.9 { Verdict::Holds } else { Verdict::Partly }
        } else {
            Verdict::of(ours.map(|s| s.mean), 92.91)
        };
        let beside = format!("; against the individual models {}", pct(stat(&gains(&individual, false))));
        out.push(Claim {
            claim: format!("better control than the shared model (Baseline 2; {}, {at})", controller_name(k)),
            paper: Some(92.91),
            verdict: v,
            reason: match v {
                Verdict::Untestable => format!(
                    "no learned model controls the plants here: of the reference score the proposed models reach {p:.2} and the shared one {b:.2}{beside}"
                ),
                Verdict::Tie => format!(
                    "both hold every plant: of the reference score the proposed models reach {p:.2} and the shared one {b:.2}{beside}"
                ),
                _ => format!(
                    "of the reference score, the proposed models reach {p:.2} and the shared one {b:.2}{}{beside}",
                    if ours.is_none() { ", so the ratio is undefined" } else { "" }
                ),
            },
            ours,
            unit: "%".into(),
        });
    }
    // "Comparable to Baseline 1": NRMSE within COMPARABLE_NRMSE times the individual's, the
    // best learned controller within COMPARABLE_SCORE of the individual's best.
    let ratio: Vec<f64> = individual.iter().filter(|x| x.1 > 0.0).map(|x| x.0 / x.1).collect();
    let ours = stat(&ratio);
    out.push(Claim {
        claim: format!(
            "prediction comparable to the individual models (Baseline 1; mean NRMSE at most {COMPARABLE_NRMSE}× theirs, {at})"
        ),
        paper: None,
        verdict: match ours {
            Some(r) if r.mean <= COMPARABLE_NRMSE => Verdict::Holds,
            _ => Verdict::DoesNot,
        },
        reason: "the paper calls its d = 2 figures (about 1.5 % against 1 %) comparable".into(),
        ours,
        unit: "× theirs".into(),
    });
    let best = |sys: &[SystemResult], m: Method| best_score(sys, m, packet_inputs);
    let pairs = per_seed(&best, Method::Individual);
    let diff: Vec<f64> = pairs.iter().map(|x| x.0 - x.1).collect();
    let (p, i) = (
        mean(&pairs.iter().map(|x| x.0).collect::<Vec<_>>()),
        mean(&pairs.iter().map(|x| x.1).collect::<Vec<_>>()),
    );
    let ours = stat(&diff);
    out.push(Claim {
        claim: format!(
            "control comparable to the individual models (Baseline 1; best learned controller within {COMPARABLE_SCORE} of theirs, {at})"
        ),
        paper: None,
        verdict: if p < 0.01 && i < 0.01 {
            Verdict::Untestable
        } else if ours.is_some_and(|d| d.mean >= -COMPARABLE_SCORE) {
            Verdict::Holds
        } else {
            Verdict::DoesNot
        },
        reason: format!("of the reference score, the proposed models reach {p:.2} and the individual ones {i:.2}"),
        ours,
        unit: "of the reference".into(),
    });
    out
}

/// How far below the best score a configuration may be and still count as "as good" in
/// [`worth_using`].
pub const WORTH_MARGIN: f64 = 0.05;

/// Per SNR and system, the proposed method's cheapest configuration (fewest uplink bits) among
/// those within [`WORTH_MARGIN`] of its best score (either normalisation reading, any d and L5
/// weight, any learned controller, with or without the buffer; never the oracle reference),
/// against the DMDc-MPC floor.
pub fn worth_using(units: &[UnitResult]) -> Vec<WorthRow> {
    let mut snrs: Vec<f64> = units.iter().map(|u| u.unit.snr_db).collect();
    snrs.sort_by(f64::total_cmp);
    snrs.dedup();
    let systems: Vec<u8> =
        units.first().map(|u| u.systems.iter().map(|s| s.system).collect()).unwrap_or_default();
    let mut out = Vec::new();
    for &snr in &snrs {
        for &id in &systems {
            // (label, scores over seeds, kbit)
            let mut options: std::collections::BTreeMap<String, (Vec<f64>, f64)> = Default::default();
            let mut floor: std::collections::BTreeMap<(usize, bool), (Vec<f64>, f64)> = Default::default();
            for u in units.iter().filter(|u| u.unit.snr_db == snr) {
                let Some(s) = u.systems.iter().find(|s| s.system == id) else { continue };
                for c in &s.control {
                    let eps = c.summary.uplink_packets.max(1) as f64 / 251.0;
                    let kbit = c.summary.uplink_bits as f64 / eps / 1e3;
                    if c.method == Method::Dmdc {
                        let e = floor.entry((c.summary.packet_inputs, c.summary.tracking)).or_default();
                        e.0.push(rel(&c.summary));
                        e.1 = kbit;
                    } else if c.method.is_proposed() && !c.summary.controller.is_oracle() {
                        let label = format!(
                            "d = {}, L5 = {}, {}, {}, M = {}{}",
                            u.unit.latent_dim,
                            u.unit.goal,
                            c.method.name(),
                            controller_name(c.summary.controller),
                            c.summary.packet_inputs,
                            if c.summary.tracking { ", tracking" } else { "" }
                        );
                        let e = options.entry(label).or_default();
                        e.0.push(rel(&c.summary));
                        e.1 = kbit;
                    }
                }
            }
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            // Among the configurations within WORTH_MARGIN of the best score, the fewest uplink
            // bits (then the higher score): what a user who wants the plant held at least cost picks.
            let top = options.values().map(|(v, _)| mean(v)).fold(f64::NEG_INFINITY, f64::max);
            let best = options
                .iter()
                .filter(|(_, (v, _))| mean(v) >= top - WORTH_MARGIN)
                .min_by(|a, b| a.1.1.total_cmp(&b.1.1).then(mean(&b.1.0).total_cmp(&mean(&a.1.0))));
            let fl = floor.values().map(|(v, k)| (mean(v), *k)).max_by(|a, b| a.0.total_cmp(&b.0));
            if let (Some((label, (v, k))), Some((f, fk))) = (best, fl) {
                out.push(WorthRow {
                    snr_db: snr,
                    system: id,
                    best: label.clone(),
                    best_score: mean(v),
                    floor_score: f,
                    kbit: (*k, fk),
                });
            }
        }
    }
    out
}
