//! The aggregation of the units' results into the report's cells (mean ± std over seeds), its
//! headline ratios and its findings.

use super::*;

/// One cell of the report from its units (one per seed): every table's mean ± std. (Over 80
/// lines on purpose: NRMSE, samples, control, physics, in the order of the tables.)
pub(super) fn cell(config: &Config, d: usize, snr: f64, goal: f64, group: &[&UnitResult]) -> Cell {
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
        .filter(|v| v.is_finite())
        .collect();
    // A rollout that diverged on any system leaves the mean undefined.
    (v.len() == c.systems.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

pub(super) fn headline(config: &Config, c: &Cell) -> Vec<Headline> {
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
        // A baseline NRMSE of 0 leaves the improvement undefined.
        if let (Some(p), Some(q)) = (p1, nrmse_mean(c, b, 0).filter(|&q| q > 0.0)) {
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

pub(super) fn findings(cells: &[Cell], depths: &[usize]) -> Vec<String> {
    let mut out = Vec::new();
    for c in cells {
        let tag = format!("d = {}, {} dB, L5 = {}", c.latent_dim, c.snr_db, c.goal);
        for m in Method::LEARNED {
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
        for m in Method::LEARNED {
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
