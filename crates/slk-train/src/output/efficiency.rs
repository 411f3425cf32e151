//! The data-efficiency curve in the report: means over seeds per system and share, and the
//! share at which the proposed method first predicts as well as the individual baseline on
//! all the data (the sample reduction it really buys).

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::experiment::{EfficiencyResult, Method};
use slk_loop::ControllerKind;

/// Means over seeds of one method at one share.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencyRow {
    /// Share of the target's trajectories.
    pub fraction: f64,
    /// Proposed or individual.
    pub method: Method,
    /// Training state packets sent.
    pub packets: f64,
    /// One-step NRMSE (%).
    pub nrmse: f64,
    /// Decoded-state LQR score.
    pub lqr_score: f64,
    /// Latent MPC score.
    pub mpc_score: f64,
}

/// One target system's curve, means over seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencyCurve {
    /// System id.
    pub system: u8,
    /// Every (share, method), the individual on all the data last.
    pub rows: Vec<EfficiencyRow>,
    /// Persistence's one-step NRMSE (%).
    pub persistence: f64,
    /// DMDc's one-step NRMSE (%) and its MPC's score.
    pub dmdc: (f64, f64),
    /// The smallest share at which the proposed NRMSE is at most the individual's on all data.
    pub matching_fraction: Option<f64>,
}

/// The whole data-efficiency section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencySummary {
    /// The headline cell it was computed for: d, SNR (dB), L5 weight.
    pub cell: (usize, f64, f64),
    /// Seeds averaged.
    pub seeds: Vec<u64>,
    /// One curve per target system.
    pub curves: Vec<EfficiencyCurve>,
}

impl EfficiencySummary {
    /// The summary of every seed's result; None when there are none.
    pub fn of(results: &[EfficiencyResult]) -> Option<EfficiencySummary> {
        let first = results.first()?;
        let n = results.len() as f64;
        let mean = |f: &dyn Fn(&EfficiencyResult) -> f64| results.iter().map(f).sum::<f64>() / n;
        let score = |p: &crate::experiment::EfficiencyPoint, k: ControllerKind| {
            p.scores.iter().find(|s| s.0 == k).map_or(0.0, |s| s.1)
        };
        let curves = first
            .systems
            .iter()
            .enumerate()
            .map(|(si, sys)| {
                let rows: Vec<EfficiencyRow> = sys
                    .points
                    .iter()
                    .enumerate()
                    .map(|(pi, p)| {
                        fn at(
                            r: &EfficiencyResult,
                            si: usize,
                            pi: usize,
                        ) -> &crate::experiment::EfficiencyPoint {
                            &r.systems[si].points[pi]
                        }
                        EfficiencyRow {
                            fraction: p.fraction,
                            method: p.method,
                            packets: mean(&|r| at(r, si, pi).packets as f64),
                            nrmse: mean(&|r| at(r, si, pi).nrmse),
                            lqr_score: mean(&|r| score(at(r, si, pi), ControllerKind::DecodedLqr)),
                            mpc_score: mean(&|r| score(at(r, si, pi), ControllerKind::LatentMpc)),
                        }
                    })
                    .collect();
                let all_data = rows.iter().rev().find(|r| r.method == Method::Individual).map(|r| r.nrmse);
                let matching_fraction = rows
                    .iter()
                    .filter(|r| r.method == Method::Proposed)
                    .find(|r| all_data.is_some_and(|a| r.nrmse <= a))
                    .map(|r| r.fraction);
                EfficiencyCurve {
                    system: sys.system,
                    rows,
                    persistence: mean(&|r| r.systems[si].persistence),
                    dmdc: (mean(&|r| r.systems[si].dmdc.0), mean(&|r| r.systems[si].dmdc.1)),
                    matching_fraction,
                }
            })
            .collect();
        Some(EfficiencySummary {
            cell: (first.unit.latent_dim, first.unit.snr_db, first.unit.goal),
            seeds: results.iter().map(|r| r.unit.seed).collect(),
            curves,
        })
    }

    /// The report's section.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let (d, snr, goal) = self.cell;
        let _ = writeln!(
            s,
            "\n## Data efficiency (the sample claim)\n\nd = {d}, {snr} dB, L5 = {goal}, seeds {:?}: one-step NRMSE (%) and closed-loop score (decoded-state LQR / latent MPC) of the proposed method against the share of the target's trajectories phase 2 gets, beside the individual baseline trained on the same share and on all of it, with the floors (persistence, DMDc on all data). [Plot](plots/efficiency.png).\n",
            self.seeds
        );
        let _ = writeln!(
            s,
            "| system | share | packets | proposed NRMSE | individual NRMSE | proposed score | individual score |\n|---|---|---|---|---|---|---|"
        );
        for c in &self.curves {
            let mut shares: Vec<f64> = c.rows.iter().map(|r| r.fraction).collect();
            shares.dedup();
            for f in shares {
                let get = |m: Method| c.rows.iter().rfind(|r| r.fraction == f && r.method == m);
                let (p, i) = (get(Method::Proposed), get(Method::Individual));
                let nr = |r: Option<&EfficiencyRow>| r.map_or("—".into(), |r| format!("{:.2}", r.nrmse));
                let sc = |r: Option<&EfficiencyRow>| {
                    r.map_or("—".into(), |r| format!("{:.2} / {:.2}", r.lqr_score, r.mpc_score))
                };
                let packets = p.or(i).map_or(0.0, |r| r.packets);
                let _ = writeln!(
                    s,
                    "| {} | {:.0} % | {packets:.0} | {} | {} | {} | {} |",
                    c.system,
                    100.0 * f,
                    nr(p),
                    nr(i),
                    sc(p),
                    sc(i)
                );
            }
            let matching = c
                .matching_fraction
                .map_or("never in the shares tried".into(), |f| format!("{:.0} %", 100.0 * f));
            let _ = writeln!(
                s,
                "| {} | floors | | persistence {:.2}, DMDc {:.2} | | DMDc MPC {:.2} | proposed matches the individual on all data at: **{matching}** |",
                c.system, c.persistence, c.dmdc.0, c.dmdc.1
            );
        }
        s
    }
}
