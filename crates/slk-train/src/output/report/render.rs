//! The report rendered as Markdown: the first screen (the answer, the claims, where the method
//! is worth using), the headline ratios, the findings matrix, the score per bit, the L5 weights
//! side by side and the per-cell details; from a [`Report`] the aggregation built.

use std::fmt::Write as _;

use super::*;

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

impl Report {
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
                for m in Method::LEARNED {
                    if !cell.systems[0].nrmse.iter().any(|x| x.method == m) {
                        continue;
                    }
                    let _ = write!(s, "| {} | {} | {} |", cell.latent_dim, cell.goal, m.name());
                    // Beyond ±1000 points a rollout diverged: the cell says whose, not ✓.
                    let mark = |wins: usize, mut margins: Vec<f64>, floor: &str| {
                        let head = if wins == n { "✓".to_string() } else { format!("{wins}/{n}") };
                        margins.sort_by(f64::total_cmp);
                        let m = margins.get(margins.len() / 2).copied().unwrap_or(f64::NAN);
                        if m.is_nan() {
                            // Both rollouts diverged (or no system has both).
                            " diverged |".to_string()
                        } else if m >= 1e3 {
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
                                    // A diverged rollout (NaN) is infinitely far off.
                                    let get = |m| {
                                        sys.nrmse
                                            .iter()
                                            .find(|x| x.method == m)
                                            .map(|x| x.values[di].mean)
                                            .map(|v| if v.is_nan() { f64::INFINITY } else { v })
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
                                match v {
                                    None => "—".into(),
                                    Some(v) if !v.is_finite() => "diverged".into(),
                                    Some(v) => format!("{v:.2}"),
                                }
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
