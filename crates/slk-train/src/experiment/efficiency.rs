//! The data-efficiency curve the paper's sample claim stands on (docs/protocol.md, "data
//! efficiency"): for the headline cell, the proposed method's one-step NRMSE and closed-loop
//! score against the share of the target's data phase 2 gets, beside the individual baseline
//! trained on the same shares and on all of it, with the floors. Behind the config's
//! `efficiency` list (empty by default: it costs about one unit per share and seed).

use serde::{Deserialize, Serialize};
use slk_sim::{Dataset, DatasetConfig};

use crate::config::Config;
use crate::error::Result;
use crate::experiment::unit::{Method, Unit, UnitSetup};
use slk_loop::{Controller, ControllerKind, Dmdc, latent_predict, nrmse, run_control_recorded, state_range};
use slk_model::train::{LinkedData, collect_over_link, train_individual_linked, train_lsk_linked};

/// One method trained on one share of one system's data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencyPoint {
    /// Share of the system's trajectories used (1: all of them): the config's share rounded
    /// to whole trajectories, at least 4.
    pub fraction: f64,
    /// Proposed (phase 2 from the reference model) or individual (from scratch).
    pub method: Method,
    /// Training state packets sent on the uplink.
    pub packets: u64,
    /// One-step NRMSE (%) on the clean test split.
    pub nrmse: f64,
    /// Closed-loop score of the latent MPC and of the decoded-state LQR (the config's loop).
    pub scores: Vec<(ControllerKind, f64)>,
}

/// One target system's curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencySystem {
    /// System id.
    pub system: u8,
    /// Every (share, method), shares in the config's order, then the individual on all data.
    pub points: Vec<EfficiencyPoint>,
    /// Persistence's one-step NRMSE (%).
    pub persistence: f64,
    /// DMDc's one-step NRMSE (%) on all the data, and its MPC's score.
    pub dmdc: (f64, f64),
}

/// The curves of one seed of the headline cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EfficiencyResult {
    /// The unit (the headline cell at one seed).
    pub unit: Unit,
    /// One entry per target system.
    pub systems: Vec<EfficiencySystem>,
}

/// The headline cell's units, one per seed: d = 2, 15 dB and L5 = 0 where the grid has
/// them, else its first values.
pub fn efficiency_units(cfg: &Config) -> Vec<Unit> {
    let pick = |v: &[f64], want: f64| if v.contains(&want) { want } else { v[0] };
    let latent_dim = if cfg.latent_dims.contains(&2) { 2 } else { cfg.latent_dims[0] };
    let (snr_db, goal) = (pick(&cfg.snr_db, 15.0), pick(&cfg.goal_weights, 0.0));
    cfg.seeds.iter().map(|&seed| Unit { latent_dim, snr_db, seed, goal }).collect()
}

/// Trains and scores every share of `cfg.efficiency` for `unit` on every target system.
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
                .map(|c| {
                    Ok((c.kind(), run_control_recorded(&scenario, c, &link, &setup.control, false)?.score))
                })
                .collect()
        };
        let point =
            |fraction: f64, method: Method, model: &slk_core::Model, data: &LinkedData| -> Result<_> {
                Ok(EfficiencyPoint {
                    fraction,
                    method,
                    packets: data.ledger.uplink.packets_attempted,
                    nrmse: nrmse(&test, 1, range, |x, us| latent_predict(model, x, us)),
                    scores: score(model, data)?,
                })
            };
        let mut points = Vec::new();
        let mut sizes: Vec<usize> = Vec::new();
        for &share in &cfg.efficiency {
            // At least 4 trajectories, so that training and validation both get one; shares
            // that round to the same count are computed once.
            let k = ((share * n as f64).round() as usize).clamp(4, n);
            if sizes.contains(&k) {
                continue;
            }
            sizes.push(k);
            let fraction = k as f64 / n as f64;
            let share = Dataset::generate(
                &scenario,
                &DatasetConfig { trajectories: k, ..Default::default() },
                unit.seed,
            )?;
            let share = collect_over_link(&share, &link, 1)?;
            let proposed = train_lsk_linked(&dsk, &share, &setup.lsk)?;
            points.push(point(fraction, Method::Proposed, &proposed.model, &share)?);
            let (individual, _) = train_individual_linked(&setup.dsk, &setup.lsk, &share)?;
            points.push(point(fraction, Method::Individual, &individual.model, &share)?);
        }
        let full = collect_over_link(&full, &link, 0)?;
        let (individual, _) = train_individual_linked(&setup.dsk, &setup.lsk, &full)?;
        points.push(point(1.0, Method::Individual, &individual.model, &full)?);
        let dmdc = Dmdc::fit(&full.dataset.train)?;
        let dmdc_score =
            run_control_recorded(&scenario, Controller::DmdcMpc(&dmdc), &link, &setup.control, false)?.score;
        systems.push(EfficiencySystem {
            system: id,
            points,
            persistence: nrmse(&test, 1, range, |x, _| *x),
            dmdc: (nrmse(&test, 1, range, |x, us| dmdc.predict(x, us)), dmdc_score),
        });
    }
    Ok(EfficiencyResult { unit: *unit, systems })
}
