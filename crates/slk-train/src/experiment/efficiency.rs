//! The data-efficiency curves the paper's sample claim stands on (docs/protocol.md, "data
//! efficiency"): for the headline cell and for the goal-oriented cell where the learned
//! controllers work, the proposed method's one-step NRMSE and closed-loop scores against the
//! amount of the target's data phase 2 gets (whole trajectories, then shares), beside the
//! individual baseline trained on the same data and on all of it, with the floors. Behind the
//! config's `efficiency_trajectories` and `efficiency` lists (empty by default: about one unit
//! of work per size, cell and seed).

use serde::{Deserialize, Serialize};
use slk_sim::{Dataset, DatasetConfig};

use crate::config::Config;
use crate::error::Result;
use crate::experiment::grid::{Method, Unit};
use crate::experiment::unit::UnitSetup;
use slk_loop::{Controller, ControllerKind, Dmdc, latent_predict, nrmse, run_control_recorded, state_range};
use slk_model::train::{LinkedData, collect_over_link, train_individual_linked, train_lsk_linked};

/// One method trained on one share of one system's data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EfficiencyPoint {
    /// Share of the system's trajectories used (1: all of them).
    pub fraction: f64,
    /// Trajectories used: the config's count, or its share rounded (at least 1). Below 4 the
    /// split has no validation trajectory, so every trajectory trains and early stopping
    /// watches the same trajectories.
    pub trajectories: usize,
    /// Proposed (phase 2 from the reference model) or individual (from scratch).
    pub method: Method,
    /// Training state packets sent on the uplink.
    pub packets: u64,
    /// One-step NRMSE (%) on the clean test split.
    pub nrmse: f64,
    /// Closed-loop score of every learned controller (the config's loop), as a fraction of
    /// the reference score.
    pub scores: Vec<(ControllerKind, f64)>,
}

/// One target system's curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EfficiencySystem {
    /// System id.
    pub system: u8,
    /// Every (share, method), shares in the config's order, then the individual on all data.
    pub points: Vec<EfficiencyPoint>,
    /// Persistence's one-step NRMSE (%).
    pub persistence: f64,
    /// DMDc's one-step NRMSE (%) on all the data, and its MPC's score (a fraction of the
    /// reference score).
    pub dmdc: (f64, f64),
}

/// The curves of one cell at one seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EfficiencyResult {
    /// The unit (the cell at one seed).
    pub unit: Unit,
    /// One entry per target system.
    pub systems: Vec<EfficiencySystem>,
}

impl EfficiencyResult {
    /// Checks that these curves can have been computed with `cfg`: the unit is one of its
    /// curve units, the systems are its target systems in order, every point's method is the
    /// proposed or the individual one with at least one trajectory, and every NRMSE is finite
    /// and >= 0 and every relative score finite and >= 0. The error names the first field that
    /// fails and its value (what `slk-train report` shows for a damaged `efficiency/` file).
    pub fn check(&self, cfg: &Config) -> std::result::Result<(), String> {
        if !efficiency_units(cfg).contains(&self.unit) {
            return Err(format!("unit {} is not one of the config's curve units", self.unit.name()));
        }
        let targets: Vec<u8> = cfg.system_ids().into_iter().filter(|&id| id != cfg.reference).collect();
        let ids: Vec<u8> = self.systems.iter().map(|s| s.system).collect();
        if ids != targets {
            return Err(format!("systems {ids:?} are not the config's target systems {targets:?}"));
        }
        let nrmse = |field: String, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{field} = {v}: must be finite and >= 0"))
            }
        };
        // A score relative to the reference exceeds 1 where the controller beats it.
        let fraction = |field: String, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{field} = {v}: must be finite and >= 0"))
            }
        };
        for (si, s) in self.systems.iter().enumerate() {
            nrmse(format!("systems[{si}].persistence"), s.persistence)?;
            nrmse(format!("systems[{si}].dmdc[0]"), s.dmdc.0)?;
            fraction(format!("systems[{si}].dmdc[1]"), s.dmdc.1)?;
            for (pi, p) in s.points.iter().enumerate() {
                let at = |rest: &str| format!("systems[{si}].points[{pi}].{rest}");
                if !matches!(p.method, Method::Proposed | Method::Individual) {
                    return Err(format!(
                        "{} = {}: must be proposed or individual",
                        at("method"),
                        p.method.name()
                    ));
                }
                if p.trajectories == 0 {
                    return Err(format!("{} = 0: must be >= 1", at("trajectories")));
                }
                nrmse(at("nrmse"), p.nrmse)?;
                for (ki, (_, v)) in p.scores.iter().enumerate() {
                    fraction(at(&format!("scores[{ki}]")), *v)?;
                }
            }
        }
        Ok(())
    }
}

/// The cells the curves are computed in, as (d, SNR, L5 weight): the headline cell (d = 2,
/// 15 dB and L5 = 0 where the grid has them, else its first values) and, when the grid has an
/// L5 weight above 0, the same d and SNR at the largest weight (where control works).
pub fn efficiency_cells(cfg: &Config) -> Vec<(usize, f64, f64)> {
    let pick = |v: &[f64], want: f64| if v.contains(&want) { want } else { v[0] };
    let latent_dim = if cfg.latent_dims.contains(&2) { 2 } else { cfg.latent_dims[0] };
    let (snr_db, goal) = (pick(&cfg.snr_db, 15.0), pick(&cfg.goal_weights, 0.0));
    let mut out = vec![(latent_dim, snr_db, goal)];
    let top = cfg.goal_weights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if top > 0.0 && top != goal {
        out.push((latent_dim, snr_db, top));
    }
    out
}

/// The units of the curves: every cell of [`efficiency_cells`] at every seed, cell by cell.
pub fn efficiency_units(cfg: &Config) -> Vec<Unit> {
    efficiency_cells(cfg)
        .into_iter()
        .flat_map(|(latent_dim, snr_db, goal)| {
            cfg.seeds.iter().map(move |&seed| Unit { latent_dim, snr_db, seed, goal })
        })
        .collect()
}

/// The trajectory counts of the curves for a system with `n` trajectories: the config's
/// counts, then its shares rounded (at least 1), each at most `n`, repeats dropped.
fn sizes(cfg: &Config, n: usize) -> Vec<usize> {
    let shares = cfg.efficiency.iter().map(|&share| (share * n as f64).round() as usize);
    let mut out: Vec<usize> = Vec::new();
    for k in cfg.efficiency_trajectories.iter().copied().chain(shares).map(|k| k.clamp(1, n)) {
        if !out.contains(&k) {
            out.push(k);
        }
    }
    out
}

/// `k` trajectories of `scenario` over `link` (stream 1, as phase 2's data): the default split
/// when it leaves a validation trajectory, else every trajectory trains and validates.
fn share_over_link(
    scenario: &slk_sim::Scenario,
    k: usize,
    link: &slk_channel::LinkParams,
    seed: u64,
) -> Result<LinkedData> {
    let split = DatasetConfig { trajectories: k, ..Default::default() };
    if split.split_sizes()?.1 > 0 {
        return Ok(collect_over_link(&Dataset::generate(scenario, &split, seed)?, link, 1)?);
    }
    let all = DatasetConfig { train_frac: 1.0, validation_frac: 0.0, ..split };
    let mut data = collect_over_link(&Dataset::generate(scenario, &all, seed)?, link, 1)?;
    data.dataset.validation.clone_from(&data.dataset.train);
    data.received_validation.clone_from(&data.received_train);
    Ok(data)
}

/// A closed loop's score as a fraction of the reference score (0 where the reference scores 0).
fn relative(s: &slk_loop::ControlSummary) -> f64 {
    if s.reference_score > 0.0 { s.score / s.reference_score } else { 0.0 }
}

/// Trains and scores every size of `cfg.efficiency` for `unit` on every target system.
pub fn run_efficiency(cfg: &Config, unit: &Unit) -> Result<EfficiencyResult> {
    cfg.validate()?;
    let setup = UnitSetup::new(cfg, unit);
    let reference = cfg.scenario(cfg.reference)?;
    let n_ref = cfg.trajectories_of(cfg.reference);
    let ref_data = Dataset::generate(
        &reference,
        &DatasetConfig { trajectories: n_ref, ..Default::default() },
        unit.seed,
    )?;
    let ref_link = cfg.link_of(cfg.reference, unit.snr_db);
    let dsk = crate::experiment::unit::phase1(
        &setup,
        &reference,
        &collect_over_link(&ref_data, &ref_link, 0)?.dataset,
    )?;
    let mut systems = Vec::new();
    for id in cfg.system_ids().into_iter().filter(|&id| id != cfg.reference) {
        let scenario = cfg.scenario(id)?;
        let link = cfg.link_of(id, unit.snr_db);
        let n = cfg.trajectories_of(id);
        let full = Dataset::generate(
            &scenario,
            &DatasetConfig { trajectories: n, ..Default::default() },
            unit.seed,
        )?;
        let test = full.test.clone();
        let range = state_range(&test);
        let score = |model: &slk_core::Model, data: &LinkedData| -> Result<Vec<(ControllerKind, f64)>> {
            let plant = Dmdc::fit(&data.dataset.train)?;
            crate::experiment::unit::controllers_of(model, None, &plant)
                .into_iter()
                .filter(|c| !c.kind().is_oracle())
                .map(|c| {
                    let s = run_control_recorded(&scenario, c, &link, &setup.control, false)?;
                    Ok((c.kind(), relative(&s)))
                })
                .collect()
        };
        let point = |k: usize, method: Method, model: &slk_core::Model, data: &LinkedData| -> Result<_> {
            Ok(EfficiencyPoint {
                fraction: k as f64 / n as f64,
                trajectories: k,
                method,
                packets: data.ledger.uplink.packets_attempted,
                nrmse: nrmse(&test, 1, range, |x, us| latent_predict(model, x, us)),
                scores: score(model, data)?,
            })
        };
        let mut points = Vec::new();
        for k in sizes(cfg, n) {
            let share = share_over_link(&scenario, k, &link, unit.seed)?;
            let proposed = train_lsk_linked(&dsk, &share, &setup.lsk)?;
            points.push(point(k, Method::Proposed, &proposed.model, &share)?);
            let (individual, _) = train_individual_linked(&setup.dsk, &setup.lsk, &share)?;
            points.push(point(k, Method::Individual, &individual.model, &share)?);
        }
        let full = collect_over_link(&full, &link, 0)?;
        let (individual, _) = train_individual_linked(&setup.dsk, &setup.lsk, &full)?;
        points.push(point(n, Method::Individual, &individual.model, &full)?);
        let dmdc = Dmdc::fit(&full.dataset.train)?;
        let dmdc_score = relative(&run_control_recorded(
            &scenario,
            Controller::DmdcMpc(&dmdc),
            &link,
            &setup.control,
            false,
        )?);
        systems.push(EfficiencySystem {
            system: id,
            points,
            persistence: nrmse(&test, 1, range, |x, _| *x),
            dmdc: (nrmse(&test, 1, range, |x, us| dmdc.predict(x, us)), dmdc_score),
        });
    }
    Ok(EfficiencyResult { unit: *unit, systems })
}
