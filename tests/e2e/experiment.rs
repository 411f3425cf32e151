//! The `--quick` experiment end to end (the same library path the `slk-train` binary takes):
//! every report cell present and finite, the floors and data sets computed once, the training samples equal to
//! what the Ledger must have counted, scores in [0, 1], the MCAP written, and `--resume`
//! redoing only a missing unit, bit for bit.

use std::path::PathBuf;
use std::sync::Mutex;

use slk_loop::ControllerKind;
use slk_model::train::Normalisation;
use slk_sim::DatasetConfig;
use slk_train::config::Config;
use slk_train::experiment::{Experiment, Method, Progress, run_unit, units};
use slk_train::output::Report;
use slk_train::output::finish_run;

fn temp_dir(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("slk-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// States sent on the uplink for the train and validation part of `trajectories`.
fn states_sent(trajectories: usize) -> u64 {
    let (train, val, _) = DatasetConfig { trajectories, ..Default::default() }.split_sizes().unwrap();
    ((train + val) * 252) as u64
}

/// The (table header, column) of every Markdown table column of `md` that is empty ("—" or
/// blank) in every row, or has no header.
fn empty_columns(md: &str) -> Vec<(String, String)> {
    let lines: Vec<&str> = md.lines().collect();
    let cells =
        |l: &str| l.trim().trim_matches('|').split('|').map(|c| c.trim().to_string()).collect::<Vec<_>>();
    let mut out = Vec::new();
    let mut i = 0;
    while i + 1 < lines.len() {
        let rule = lines[i + 1].trim();
        if !(lines[i].starts_with('|')
            && rule.starts_with("|-")
            && rule.chars().all(|c| c == '|' || c == '-'))
        {
            i += 1;
            continue;
        }
        let head = cells(lines[i]);
        let rows: Vec<Vec<String>> =
            lines[i + 2..].iter().take_while(|l| l.starts_with('|')).map(|l| cells(l)).collect();
        for (k, h) in head.iter().enumerate() {
            let blank = |v: &str| v.is_empty() || v.chars().all(|c| c == '—' || c == '/' || c == ' ');
            if h.is_empty() || (!rows.is_empty() && rows.iter().all(|r| r.get(k).is_none_or(|v| blank(v)))) {
                out.push((lines[i].to_string(), h.clone()));
            }
        }
        i += 2 + rows.len();
    }
    out
}

#[test]
fn quick_run_report_is_complete_sane_and_resumable() {
    let out = temp_dir("quick");
    let cfg = Config::quick();
    let exp = Experiment::create(cfg.clone(), &out, false).unwrap();
    let results = exp.run(&|_: &Progress| {}).unwrap();
    // The units of one (system, SNR, seed) shared the floor: one per system, not one per unit.
    assert_eq!(
        cfg.latent_dims.len() * cfg.goal_weights.len(),
        2,
        "the quick grid has two units a floor serves"
    );
    assert_eq!(exp.floors_computed(), 5);
    // And the data sets with their trip over the link: once for the grid's one (SNR, seed).
    assert_eq!(exp.data_sets_computed(), 1);
    // And each unit computed alone, with nothing shared, gives the same file.
    for (i, (u, r)) in units(&cfg).iter().zip(&results).enumerate() {
        let alone = run_unit(&cfg, u, Experiment::records(&cfg, i), None).unwrap();
        assert_eq!(
            serde_json::to_string(&alone).unwrap(),
            serde_json::to_string(r).unwrap(),
            "unit {}",
            u.name()
        );
    }
    let report = finish_run(&exp, &results).unwrap();
    for f in ["report.md", "report.json", "config.toml", "episodes.mcap", "plots/episode_system1.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let json: Report =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(json.cells.len(), cfg.latent_dims.len() * cfg.snr_db.len() * cfg.goal_weights.len());
    for cell in &json.cells {
        assert_eq!(cell.systems.len(), 5);
        for s in &cell.systems {
            // Prediction: every method (the shared baseline with L5 too) at every depth, finite,
            // floors there.
            // The config's normalisation reading is `proposed`; the other one runs beside it.
            let other = match cfg.lsk.normalisation {
                Normalisation::PerSystem => Method::ProposedReference,
                Normalisation::Reference => Method::ProposedPerSystem,
            };
            let want: Vec<Method> = Method::ALL
                .iter()
                .copied()
                .filter(|m| {
                    !matches!(m, Method::ProposedPerSystem | Method::ProposedReference) || *m == other
                })
                .collect();
            let got: Vec<Method> = s.nrmse.iter().map(|n| n.method).collect();
            assert_eq!(got, want, "system {}", s.system);
            for n in &s.nrmse {
                assert_eq!(n.values.len(), cfg.depths.len());
                for v in &n.values {
                    assert!(v.mean.is_finite() && v.mean >= 0.0, "{:?} system {}: {v:?}", n.method, s.system);
                }
            }
            // The floors at depth 1: persistence is the unmodelled error, DMDc well below it.
            let get = |m: Method| s.nrmse.iter().find(|n| n.method == m).unwrap().values[0].mean;
            assert!(get(Method::Dmdc) < get(Method::Persistence), "system {}", s.system);
            // Samples: exactly the states the link was handed, delivered ≤ sent, bits 128 per state.
            for x in &s.samples {
                let expect = match x.method {
                    Method::Proposed | Method::ProposedPerSystem | Method::ProposedReference
                        if s.system != cfg.reference =>
                    {
                        states_sent(cfg.adapt_trajectories())
                    }
                    _ => states_sent(cfg.trajectories),
                };
                assert_eq!(x.attempted.mean as u64, expect, "{:?} system {}", x.method, s.system);
                assert!(x.delivered.mean <= x.attempted.mean && x.delivered.mean > 0.8 * x.attempted.mean);
                assert_eq!(x.bits.mean, x.attempted.mean * 128.0);
            }
            // Training lengths: every learned method, the best epoch within the epochs run, the
            // run within its phase's cap plus the polish; the proposed model's rule on a target.
            let learned: Vec<Method> =
                want.iter().copied().filter(|m| !matches!(m, Method::Persistence | Method::Dmdc)).collect();
            assert_eq!(s.epochs.iter().map(|e| e.method).collect::<Vec<_>>(), learned, "system {}", s.system);
            for e in &s.epochs {
                let proposed_phase2 = s.system != cfg.reference && e.method.is_proposed();
                let phase = if proposed_phase2 {
                    (cfg.lsk.max_epochs, cfg.lsk.koopman_refit, cfg.lsk.polish_epochs)
                } else {
                    (cfg.dsk.max_epochs, cfg.dsk.koopman_refit, cfg.dsk.polish_epochs)
                };
                let most = phase.0 + if phase.1 { phase.2 } else { 0 };
                assert!(e.best.n == cfg.seeds.len() && e.run.n == cfg.seeds.len(), "{e:?}");
                assert!(e.best.mean >= 1.0 && e.best.mean <= e.run.mean, "{e:?}");
                assert!(e.run.mean <= most as f64 && e.at_cap <= e.run.n, "{e:?}");
                if e.run.n == 1 {
                    assert_eq!(e.at_cap == 1, e.run.mean == most as f64, "{e:?}");
                }
            }
            assert_eq!(s.latent_rule.is_some(), s.system != cfg.reference, "system {}", s.system);
            // Control: every learned method with its four controllers (three learned, the
            // oracle reference), plus the floor, with the config's loop (buffer, ack,
            // tracking), without tracking, and without either.
            let learned = 4; // proposed, the other reading, individual, shared
            assert_eq!(s.control.len(), 3 * (3 * learned + 1) + learned);
            let m = cfg.control.packet_inputs;
            assert!(s.control.iter().any(|c| c.packet_inputs == m && c.ack && c.tracking));
            assert!(s.control.iter().any(|c| c.packet_inputs == m && c.ack && !c.tracking));
            assert!(s.control.iter().any(|c| c.packet_inputs == 1 && !c.ack && !c.tracking));
            for c in &s.control {
                for v in [c.score.mean, c.reference.mean] {
                    assert!((0.0..=1.0).contains(&v), "{:?} {:?}: {v}", c.method, c.controller);
                }
                assert!(c.reference.mean > 0.9, "the true-model LQR scores near 1: {}", c.reference.mean);
                // One uplink packet per step (251 per episode) of d values (latent) or 4 (floor),
                // 32 bits each, and the ack bit when on; downlink M values of 32 bits at most,
                // and with tracking the plan's start estimate (as many values as the uplink's;
                // the decoded controllers' is the decoded state, 4 values).
                let values = if c.method == Method::Dmdc { 4.0 } else { cell.latent_dim as f64 };
                let ack = if c.ack { 251.0 } else { 0.0 };
                assert_eq!(c.uplink_bits_per_episode.mean, 251.0 * values * 32.0 + ack);
                let decoded = matches!(c.controller, ControllerKind::DecodedMpc | ControllerKind::DecodedLqr);
                let reference = if decoded { 4.0 } else { values };
                let down = c.packet_inputs as f64 + if c.tracking { reference } else { 0.0 };
                assert!(c.downlink_bits_per_episode.mean <= 251.0 * down * 32.0);
                assert!(c.downlink_bits_per_episode.mean >= 251.0 * 32.0);
            }
        }
    }
    assert!(!json.headline.is_empty() && !json.findings.is_empty() && !json.interpretations.is_empty());
    // The first screen: the claims with verdicts, then where the method is worth using; the
    // per-cell tables in report-details.md, the score per bit in report.md.
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let details = std::fs::read_to_string(out.join("report-details.md")).unwrap();
    // No table has a column without a header or without a value in any row.
    assert_eq!(empty_columns(&md), [], "report.md");
    assert_eq!(empty_columns(&details), [], "report-details.md");
    assert!(!md.contains("### Prediction NRMSE") && details.contains("### Prediction NRMSE (%), depth 1"));
    assert!(details.contains("## d = 2, 15 dB, L5 weight 0") && md.contains("(report-details.md)"));
    assert!(details.contains("### Training epochs of each learned model's last phase"));
    assert!(details.contains("The mined latent rules of the first seed") && details.contains("`always["));
    assert!(
        md.contains("## Score per transmitted bit") && md.contains("| 15 dB | 2 | 0 | dmdc / dmdc-mpc | 4 |")
    );
    for png in [
        "nrmse_d2_snr15_goal0",
        "samples_d2_snr15_goal0",
        "control_d2_snr15_goal0",
        "training_d2_snr15_seed0_goal0",
    ] {
        assert!(md.contains(&format!("(plots/{png}.png)")), "{png} linked");
        assert!(out.join("plots").join(format!("{png}.png")).exists(), "{png} written");
    }
    let head: Vec<&str> = md.lines().take(60).collect();
    let at = |needle: &str| head.iter().position(|l| l.contains(needle));
    let (claims, worth) =
        (at("## Does the method work here?").unwrap(), at("### Where the method is worth using").unwrap());
    assert!(claims < worth, "{head:#?}");
    // The one-paragraph answer opens the first screen: how many pairs hold, or that none does.
    let short = at("**In short.**").expect("the first screen opens with its answer");
    assert!(claims < short && short < worth, "{head:#?}");
    assert!(head[short].contains("(SNR, system) pairs"), "{}", head[short]);
    let rows = |from: usize, to: usize| {
        head[from..to]
            .iter()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| claim") && !l.starts_with("| SNR"))
            .count()
    };
    assert_eq!(rows(claims, worth), json.claims.len());
    assert!(json.claims.len() >= 3, "samples, prediction and control claims");
    for c in &json.claims {
        assert!(
            head.iter().any(|l| l.contains(&c.claim) && l.contains(&format!("**{}**", c.verdict.words()))),
            "{}",
            c.claim
        );
    }
    assert_eq!(json.worth_using.len(), 5 * cfg.snr_db.len());
    assert!(rows(worth, head.len()) >= json.worth_using.len());
    assert_eq!(json, report);
    // Resume: remove one unit's file; only that unit is recomputed, and it comes back identical.
    let units: Vec<PathBuf> =
        std::fs::read_dir(out.join("units")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(units.len(), results.len());
    let victim = units.iter().find(|p| p.to_string_lossy().contains("goal10")).unwrap();
    let before = std::fs::read(victim).unwrap();
    std::fs::remove_file(victim).unwrap();
    assert!(
        Experiment::create(cfg.clone(), &out, false).is_err(),
        "an existing run folder is never overwritten"
    );
    let again = Experiment::create(cfg.clone(), &out, true).unwrap();
    let fresh = Mutex::new(0);
    let results2 = again
        .run(&|p: &Progress| {
            if !p.resumed {
                *fresh.lock().unwrap() += 1;
            }
        })
        .unwrap();
    assert_eq!(*fresh.lock().unwrap(), 1);
    let after = std::fs::read(victim).unwrap();
    let strip = |b: &[u8]| {
        let mut v: serde_json::Value = serde_json::from_slice(b).unwrap();
        v.as_object_mut().unwrap().remove("seconds");
        v.as_object_mut().unwrap().remove("stage_seconds");
        v
    };
    assert_eq!(strip(&before), strip(&after), "same seed, same results");
    assert_eq!(results2.len(), results.len());
    // Resuming under another config is refused; nothing in the folder changes.
    let other = Config { seeds: vec![1], ..cfg };
    let e = Experiment::create(other, &out, true).unwrap_err().to_string();
    assert!(e.contains("another config"), "{e}");
    std::fs::remove_dir_all(&out).unwrap();
}

/// A plant unlike the paper's five (lighter cart, longer and heavier pole than system 1,
/// friction, another β), defined in the config.
fn own_plant() -> &'static str {
    "[[plants]]\nname = \"mine\"\npole_mass = 2.0\ncart_mass = 8.0\npole_length = 0.9\ncart_friction = 0.5\nbeta = 1.5\nrule = \"always[151,251]((p >= 1.3) && (p <= 1.7) && (theta <= 0.1) && (theta >= -0.1))\"\n"
}

#[test]
fn a_user_defined_plant_runs_as_target_and_as_reference() {
    for reference in [1u8, 101] {
        let out = temp_dir(&format!("plant{reference}"));
        let text = format!(
            "systems = [1]\nreference = {reference}\nlatent_dims = [2]\nsnr_db = [15.0]\nseeds = [0]\ngoal_weights = [10.0]\ntrajectories = 30\nadapt_fraction = 0.3\n[dsk]\nmax_epochs = 15\n[lsk]\nmax_epochs = 15\n[control]\nepisodes = 3\n{}",
            own_plant()
        );
        let cfg = Config::from_toml(&text, "plant.toml").unwrap();
        assert_eq!(cfg.system_ids(), vec![1, 101]);
        let exp = Experiment::create(cfg.clone(), &out, false).unwrap();
        let results = exp.run(&|_: &Progress| {}).unwrap();
        finish_run(&exp, &results).unwrap();
        let plant = results[0].systems.iter().find(|s| s.system == 101).unwrap();
        assert_eq!(plant.beta, 1.5);
        assert!(plant.rule.contains("1.3") && plant.rule.contains("1.7"), "{}", plant.rule);
        for c in &plant.control {
            assert!(c.summary.score.is_finite() && (0.0..=1.0).contains(&c.summary.score));
            assert!(c.summary.reference_score >= 0.9, "the true-model LQR holds the new plant: {c:?}");
        }
        for n in &plant.nrmse {
            assert!(n.values.iter().all(|v| v.is_some_and(f64::is_finite)), "{n:?}");
        }
        // The saved models of the plant load in slk-core, with the decoded controllers' plant
        // block (format version 2): the fitted full-state model and a stabilising gain.
        for m in ["proposed", "individual"] {
            let path = out.join("models").join(results[0].unit.name()).join(format!("{m}_system101.slk"));
            let bytes = std::fs::read(&path).unwrap();
            let model = slk_core::Model::from_bytes(&bytes).unwrap();
            let (a, b, k) = model.plant().expect("every method's file carries its plant block");
            assert_eq!((a.len(), b.len(), k.len()), (16, 4, 4));
            assert!(k.iter().any(|v| *v != 0.0), "{k:?}");
        }
        // Goals that move (L5 > 0 at 15 dB): the proposed model's four controllers and the floor,
        // both frames, every move of the config.
        assert_eq!(plant.moved_goals.len(), 2 * cfg.goal_moves.len() * 5);
        for g in &plant.moved_goals {
            assert!((0.0..=1.0).contains(&g.score) && g.reference_score > 0.9, "{g:?}");
        }
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(md.contains("## Goals that move") && md.contains("oracle-lqr †"));
        std::fs::remove_dir_all(&out).unwrap();
    }
}

#[test]
fn bad_plant_definitions_name_the_field_and_create_no_run_folder() {
    let base = own_plant();
    let cases: Vec<(String, &str)> = vec![
        (base.replace("pole_mass = 2.0", "pole_mass = -2.0"), "plants[0].pole_mass"),
        (base.replace("cart_mass = 8.0", "cart_mass = 0.0"), "plants[0].cart_mass"),
        (base.replace("pole_length = 0.9", "pole_length = 0.0"), "plants[0].pole_length"),
        (base.replace("pole_mass = 2.0", "pole_mass = nan"), "plants[0].pole_mass"),
        (base.replace("beta = 1.5", "beta = 1e6"), "plants[0].beta"),
        (base.replace("beta = 1.5", "beta = 1.5\ncolour = \"red\""), "colour"),
        (base.replace("cart_friction = 0.5", "cart_friction = -0.5"), "plants[0].cart_friction"),
        (format!("{base}trajectories = 3\n"), "plants[0].trajectories"),
        (format!("{base}{}", base), "plants[1].name"),
        (format!("reference = 102\n{base}"), "reference"),
        (with_rule(base, "always[151,251](p >= "), "plants[0].rule"),
        (with_rule(base, "always[151,251](height >= 1.0)"), "plants[0].rule"),
        (with_rule(base, "always[300,400]((p >= 1.3) && (p <= 1.7))"), "past the episode's last sample 251"),
        (
            base.replace(
                "pole_length = 0.9",
                "pole_length = 0.9\ninitial = [[1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]]",
            ),
            "plants[0].initial",
        ),
    ];
    for (text, field) in cases {
        let e = Config::from_toml(&text, "plant.toml").unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
        // The experiment refuses it before making the folder.
        if let Ok(cfg) = toml_lenient(&text) {
            let out = temp_dir("badplant");
            assert!(Experiment::create(cfg, &out, false).is_err());
            assert!(!out.exists(), "{field}: a run folder was created");
        }
    }
}

/// `plant` with its rule replaced by `rule`.
fn with_rule(plant: &str, rule: &str) -> String {
    let kept: Vec<&str> = plant.lines().filter(|l| !l.starts_with("rule = ")).collect();
    format!("{}\nrule = {rule:?}\n", kept.join("\n"))
}

/// The config as serde reads it, without validation (to hand a bad one to the experiment).
fn toml_lenient(text: &str) -> Result<Config, toml::de::Error> {
    toml::from_str(text)
}

#[test]
fn the_data_efficiency_curves_are_computed_reported_and_resumed() {
    let out = temp_dir("efficiency");
    // One trajectory, then 10 % (4 of 40) and 2.5 % (rounds to the 1 already listed:
    // computed once).
    let cfg = Config { efficiency_trajectories: vec![1], efficiency: vec![0.1, 0.025], ..Config::quick() };
    let exp = Experiment::create(cfg, &out, false).unwrap();
    let results = exp.run(&|_| {}).unwrap();
    exp.run_efficiency().unwrap();
    let report = finish_run(&exp, &results).unwrap();
    // The headline cell and the goal-oriented cell (the quick grid's largest L5 weight).
    let cells: Vec<(usize, f64, f64)> = report.efficiency.iter().map(|e| e.cell).collect();
    assert_eq!(cells, [(2, 15.0, 0.0), (2, 15.0, 10.0)]);
    let n = exp.config.trajectories as f64;
    for e in &report.efficiency {
        assert_eq!(e.curves.len(), 4, "every target system");
        for c in &e.curves {
            let sizes: Vec<(usize, Method)> = c.rows.iter().map(|r| (r.trajectories, r.method)).collect();
            assert_eq!(
                sizes,
                [
                    (1, Method::Proposed),
                    (1, Method::Individual),
                    (4, Method::Proposed),
                    (4, Method::Individual),
                    (40, Method::Individual)
                ]
            );
            assert!(c.rows.iter().all(|r| (r.fraction - r.trajectories as f64 / n).abs() < 1e-12));
            assert!(c.rows.iter().all(|r| r.nrmse.is_finite()
                && r.nrmse > 0.0
                && r.scores.len() == 3
                && r.scores.iter().all(|s| (0.0..=1.5).contains(&s.1))));
            assert!(c.rows.windows(2).all(|w| w[0].packets <= w[1].packets), "more data, more packets");
            // One trajectory is sent once (it trains and validates), 40 as the 70/15 split.
            assert_eq!(c.rows[0].packets, 252.0);
            assert_eq!(c.rows[4].packets, states_sent(40) as f64);
            let all = &c.rows[4];
            let first = c.rows.iter().find(|r| r.method == Method::Proposed && r.nrmse <= all.nrmse);
            assert_eq!(c.matching_nrmse, first.map(|r| r.trajectories));
            let first = c.rows.iter().find(|r| {
                r.method == Method::Proposed
                    && r.best_score() >= all.best_score() - slk_train::output::WORTH_MARGIN
            });
            let testable = all.best_score() >= 0.01;
            assert_eq!(c.matching_score, first.filter(|_| testable).map(|r| r.trajectories));
        }
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("## Data efficiency (the sample claim), d = 2, 15 dB, L5 = 10")
            && md.contains(" | 1 (")
            && md.contains("matches in NRMSE at")
    );
    assert!(out.join("plots/efficiency_d2_snr15_goal0.png").exists());
    assert!(out.join("plots/efficiency_d2_snr15_goal10.png").exists());
    // On disk, one file per cell and seed; a second call computes nothing and the report is
    // the same.
    let file = out.join("efficiency").join("d2_snr15_seed0_goal10.json");
    let before = std::fs::metadata(&file).unwrap().modified().unwrap();
    exp.run_efficiency().unwrap();
    assert_eq!(std::fs::metadata(&file).unwrap().modified().unwrap(), before);
    assert_eq!(finish_run(&exp, &results).unwrap(), report);
    // Without the lists nothing is computed and the report has no such section.
    assert!(Report::build(&Config::quick(), &results).efficiency.is_empty());
    // A damaged curve file is an error naming the field, never rendered.
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    v["systems"][0]["points"][0]["nrmse"] = serde_json::json!(-1.0);
    std::fs::write(&file, v.to_string()).unwrap();
    let e = exp.load_efficiency().unwrap_err().to_string();
    assert!(e.contains("does not match") && e.contains("systems[0].points[0].nrmse = -1"), "{e}");
    std::fs::remove_dir_all(&out).unwrap();
}
