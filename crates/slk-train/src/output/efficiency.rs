//! The data-efficiency curves in the report: means over seeds per system and size, and the
//! size at which the proposed method first predicts, and first controls, as well as the
//! individual baseline on all the data (the sample reduction it really buys).

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::experiment::{EfficiencyPoint, EfficiencyResult, Method};
use crate::output::{WORTH_MARGIN, controller_name};
use slk_loop::ControllerKind;

/// The learned controllers of the curves, in table order.
const CONTROLLERS: [ControllerKind; 3] =
    [ControllerKind::DecodedMpc, ControllerKind::DecodedLqr, ControllerKind::LatentMpc];

/// Means over seeds of one method at one size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencyRow {
    /// Share of the target's trajectories.
    pub fraction: f64,
    /// Trajectories used.
    pub trajectories: usize,
    /// Proposed or individual.
    pub method: Method,
    /// Training state packets sent.
    pub packets: f64,
    /// One-step NRMSE (%).
    pub nrmse: f64,
    /// Score of each learned controller (decoded MPC, decoded LQR, latent MPC), a fraction of
    /// the reference score.
    pub scores: Vec<(ControllerKind, f64)>,
}

impl EfficiencyRow {
    /// The best learned controller's score.
    pub fn best_score(&self) -> f64 {
        self.scores.iter().map(|s| s.1).fold(0.0, f64::max)
    }
}

/// One target system's curve, means over seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencyCurve {
    /// System id.
    pub system: u8,
    /// Every (size, method), the individual on all the data last.
    pub rows: Vec<EfficiencyRow>,
    /// Persistence's one-step NRMSE (%).
    pub persistence: f64,
    /// DMDc's one-step NRMSE (%) and its MPC's score (a fraction of the reference).
    pub dmdc: (f64, f64),
    /// The fewest trajectories at which the proposed NRMSE is at most the individual's on all
    /// data.
    pub matching_nrmse: Option<usize>,
    /// The fewest trajectories at which the proposed method's best learned controller scores
    /// within [`WORTH_MARGIN`] of the individual's best on all data (`None` also where no
    /// learned controller scores above 0.01 on all data: nothing to match).
    pub matching_score: Option<usize>,
}

/// One cell's data-efficiency section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencySummary {
    /// The cell it was computed for: d, SNR (dB), L5 weight.
    pub cell: (usize, f64, f64),
    /// Seeds averaged.
    pub seeds: Vec<u64>,
    /// One curve per target system.
    pub curves: Vec<EfficiencyCurve>,
}

fn score_of(p: &EfficiencyPoint, k: ControllerKind) -> f64 {
    p.scores.iter().find(|s| s.0 == k).map_or(0.0, |s| s.1)
}

impl EfficiencySummary {
    /// One summary per cell of `results` (cells in order of first appearance).
    pub fn of_cells(results: &[EfficiencyResult]) -> Vec<EfficiencySummary> {
        let key = |r: &EfficiencyResult| (r.unit.latent_dim, r.unit.snr_db.to_bits(), r.unit.goal.to_bits());
        let mut keys = Vec::new();
        for r in results {
            if !keys.contains(&key(r)) {
                keys.push(key(r));
            }
        }
        keys.iter()
            .filter_map(|k| {
                let cell: Vec<EfficiencyResult> = results.iter().filter(|r| key(r) == *k).cloned().collect();
                EfficiencySummary::of(&cell)
            })
            .collect()
    }

    /// The summary of every seed's result of one cell; None when there are none.
    pub fn of(results: &[EfficiencyResult]) -> Option<EfficiencySummary> {
        let first = results.first()?;
        let n = results.len() as f64;
        let mean = |f: &dyn Fn(&EfficiencyResult) -> f64| results.iter().map(f).sum::<f64>() / n;
        let curves = first
            .systems
            .iter()
            .enumerate()
            .map(|(si, sys)| {
                let at =
                    |r: &EfficiencyResult, pi: usize| -> EfficiencyPoint { r.systems[si].points[pi].clone() };
                let rows: Vec<EfficiencyRow> = sys
                    .points
                    .iter()
                    .enumerate()
                    .map(|(pi, p)| EfficiencyRow {
                        fraction: p.fraction,
                        trajectories: p.trajectories,
                        method: p.method,
                        packets: mean(&|r| at(r, pi).packets as f64),
                        nrmse: mean(&|r| at(r, pi).nrmse),
                        scores: CONTROLLERS
                            .iter()
                            .map(|&k| (k, mean(&|r| score_of(&at(r, pi), k))))
                            .collect(),
                    })
                    .collect();
                let all_data = rows.iter().rfind(|r| r.method == Method::Individual);
                let proposed = || rows.iter().filter(|r| r.method == Method::Proposed);
                let matching_nrmse =
                    all_data.and_then(|a| proposed().find(|r| r.nrmse <= a.nrmse)).map(|r| r.trajectories);
                let matching_score = all_data
                    .filter(|a| a.best_score() >= 0.01)
                    .and_then(|a| proposed().find(|r| r.best_score() >= a.best_score() - WORTH_MARGIN))
                    .map(|r| r.trajectories);
                EfficiencyCurve {
                    system: sys.system,
                    rows,
                    persistence: mean(&|r| r.systems[si].persistence),
                    dmdc: (mean(&|r| r.systems[si].dmdc.0), mean(&|r| r.systems[si].dmdc.1)),
                    matching_nrmse,
                    matching_score,
                }
            })
            .collect();
        Some(EfficiencySummary {
            cell: (first.unit.latent_dim, first.unit.snr_db, first.unit.goal),
            seeds: results.iter().map(|r| r.unit.seed).collect(),
            curves,
        })
    }

    /// The file-name tag of the cell, as the other per-cell plots have it.
    pub fn tag(&self) -> String {
        let (d, snr, goal) = self.cell;
        format!("d{d}_snr{snr}_goal{goal}")
    }

    /// The report's section of this cell.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let (d, snr, goal) = self.cell;
        let names = CONTROLLERS.map(controller_name).join(" / ");
        let _ = writeln!(
            s,
            "\n## Data efficiency (the sample claim), d = {d}, {snr} dB, L5 = {goal}\n\nSeeds {:?}: one-step NRMSE (%) and closed-loop scores ({names}, fractions of the reference) of the proposed method against the trajectories of the target's data phase 2 gets, beside the individual baseline trained on the same trajectories and on all of them, with the floors (persistence, DMDc on all data). Below 4 trajectories no trajectory is held out: early stopping watches the training trajectories. \"matches\": the fewest trajectories at which the proposed method predicts as well as the individual on all data, and at which its best learned controller scores within {WORTH_MARGIN} of the individual's best on all data. [Plot](plots/efficiency_{}.png).\n",
            self.seeds,
            self.tag()
        );
        let _ = writeln!(
            s,
            "| system | trajectories (share) | packets | proposed NRMSE | individual NRMSE | proposed scores | individual scores |\n|---|---|---|---|---|---|---|"
        );
        for c in &self.curves {
            let mut sizes: Vec<usize> = c.rows.iter().map(|r| r.trajectories).collect();
            sizes.dedup();
            for k in sizes {
                let get = |m: Method| c.rows.iter().rfind(|r| r.trajectories == k && r.method == m);
                let (p, i) = (get(Method::Proposed), get(Method::Individual));
                let nr = |r: Option<&EfficiencyRow>| r.map_or("—".into(), |r| format!("{:.2}", r.nrmse));
                let sc = |r: Option<&EfficiencyRow>| {
                    r.map_or("—".into(), |r| {
                        r.scores.iter().map(|s| format!("{:.2}", s.1)).collect::<Vec<_>>().join(" / ")
                    })
                };
                let Some(any) = p.or(i) else { continue };
                let _ = writeln!(
                    s,
                    "| {} | {k} ({:.0} %) | {:.0} | {} | {} | {} | {} |",
                    c.system,
                    100.0 * any.fraction,
                    any.packets,
                    nr(p),
                    nr(i),
                    sc(p),
                    sc(i)
                );
            }
            let at = |m: Option<usize>| match m {
                None => "never in the sizes tried".to_string(),
                Some(1) => "1 trajectory".to_string(),
                Some(k) => format!("{k} trajectories"),
            };
            // Where no learned controller holds a plant even on all the data, "matching" in
            // score measures nothing.
            let all_best =
                c.rows.iter().rfind(|r| r.method == Method::Individual).map_or(0.0, |r| r.best_score());
            let in_score = if all_best < 0.01 {
                "— (no learned controller holds the plant here, even on all data)".to_string()
            } else {
                format!("**{}**", at(c.matching_score))
            };
            let _ = writeln!(
                s,
                "| {} | floors | | persistence {:.2}, DMDc {:.2} | | DMDc MPC {:.2} | matches in NRMSE at **{}**, in score at {in_score} |",
                c.system,
                c.persistence,
                c.dmdc.0,
                c.dmdc.1,
                at(c.matching_nrmse),
            );
        }
        s
    }
}
