//! The moving-goal table: every controller of the proposed models (and the floor) with the
//! rule's target moved at run time, per frame and move, aggregated over seeds, then rendered.

use std::collections::BTreeMap;
use std::fmt::Write;

use serde::{Deserialize, Serialize};
use slk_loop::{ControllerKind, GoalFrame};

use crate::experiment::{Method, UnitResult};
use crate::output::controller_label;

/// One row of the moving-goal table: a cell, frame and controller, with the fraction of the
/// reference per move and system (mean over seeds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalRow {
    /// Latent dimension d.
    pub latent_dim: usize,
    /// Mean SNR (dB).
    pub snr_db: f64,
    /// L5 weight.
    pub goal: f64,
    /// What the sensor encodes and the controllers aim at.
    pub frame: GoalFrame,
    /// The method (proposed, or the DMDc floor).
    pub method: Method,
    /// The controller.
    pub controller: ControllerKind,
    /// Per move Δ (m), the fraction of the reference per system, in system order.
    pub by_delta: Vec<(f64, Vec<f64>)>,
}

/// The moving-goal rows of `units`, in grid order (empty when no unit evaluated moved goals).
pub fn goal_rows(units: &[UnitResult]) -> Vec<GoalRow> {
    // (d, snr, goal, frame, method, controller) -> Δ -> system -> fractions over seeds
    type Key = (usize, u64, u64, u8, String, String);
    type BySystem = BTreeMap<u8, Vec<f64>>;
    let mut acc: BTreeMap<Key, (GoalRow, BTreeMap<u64, BySystem>)> = BTreeMap::new();
    for u in units {
        for s in &u.systems {
            for m in &s.moved_goals {
                let key = (
                    u.unit.latent_dim,
                    u.unit.snr_db.to_bits(),
                    u.unit.goal.to_bits(),
                    m.frame as u8,
                    m.method.name().to_string(),
                    format!("{:?}", m.controller),
                );
                let row = GoalRow {
                    latent_dim: u.unit.latent_dim,
                    snr_db: u.unit.snr_db,
                    goal: u.unit.goal,
                    frame: m.frame,
                    method: m.method,
                    controller: m.controller,
                    by_delta: Vec::new(),
                };
                let e = acc.entry(key).or_insert_with(|| (row, BTreeMap::new()));
                let r = if m.reference_score > 0.0 { m.score / m.reference_score } else { 0.0 };
                e.1.entry(m.delta.to_bits()).or_default().entry(s.system).or_default().push(r);
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    acc.into_values()
        .map(|(mut row, deltas)| {
            let mut by: Vec<(f64, Vec<f64>)> = deltas
                .into_iter()
                .map(|(d, systems)| (f64::from_bits(d), systems.values().map(|v| mean(v)).collect()))
                .collect();
            by.sort_by(|a, b| a.0.total_cmp(&b.0));
            row.by_delta = by;
            row
        })
        .collect()
}

/// The moving-goal section of report.md (empty when there are no rows).
pub fn render_goals(rows: &[GoalRow]) -> String {
    let mut s = String::new();
    let Some(first) = rows.first() else { return s };
    let _ = writeln!(
        s,
        "\n## Goals that move\n\nThe rule's target β moved by Δ at run time, no model retrained (docs/control.md#goals-that-move): fraction of the reference (the true LQR at the moved target, exact state) per system, mean over seeds. *absolute*: the sensor encodes the state as it is and the controllers aim at β + Δ; *relative*: the sensor encodes the deviation from the goal and the controllers aim at the trained target.\n"
    );
    let deltas: Vec<f64> = first.by_delta.iter().map(|d| d.0).collect();
    let mut cell = None;
    for r in rows {
        let here = (r.latent_dim, r.snr_db.to_bits(), r.goal.to_bits());
        if cell != Some(here) {
            cell = Some(here);
            let _ = writeln!(s, "\n### d = {}, {} dB, L5 = {}\n", r.latent_dim, r.snr_db, r.goal);
            let _ = write!(s, "| frame | method / controller |");
            for d in &deltas {
                let _ = write!(s, " Δ = {d:+} m |");
            }
            let _ = writeln!(s, "\n|---|---|{}", "---|".repeat(deltas.len()));
        }
        let frame = match r.frame {
            GoalFrame::Absolute => "absolute",
            GoalFrame::Relative => "relative",
        };
        let _ = write!(s, "| {frame} | {} / {} |", r.method.name(), controller_label(r.controller));
        for (_, v) in &r.by_delta {
            let vals: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
            let _ = write!(s, " {} |", vals.join(" / "));
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "\n{}\n", crate::output::ORACLE_NOTE);
    s
}
