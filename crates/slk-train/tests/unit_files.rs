//! Unit files read back are checked against the run's config (`UnitResult::check`): a file
//! that does not match it is an error naming the field and the value (`slk-train report`), or
//! counted as damaged and computed again (`--resume`), never rendered as if it did. On the
//! committed quick run of `tests/golden/quick/`.

use std::path::{Path, PathBuf};
use std::process::Command;

use slk_train::config::Config;
use slk_train::experiment::{UnitResult, units};

fn golden() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/quick")
}

fn config() -> Config {
    Config::from_toml(&std::fs::read_to_string(golden().join("config.toml")).unwrap(), "config.toml").unwrap()
}

fn results(cfg: &Config) -> Vec<UnitResult> {
    units(cfg)
        .iter()
        .map(|u| {
            let path = golden().join("units").join(format!("{}.json", u.name()));
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
        })
        .collect()
}

#[test]
fn the_committed_units_pass_and_every_mismatch_names_its_field() {
    let cfg = config();
    let rs = results(&cfg);
    for r in &rs {
        r.check(&cfg).unwrap();
    }
    let fails = |cfg: &Config, r: &UnitResult, want: &str| {
        let e = r.check(cfg).unwrap_err();
        assert!(e.contains(want), "{e:?} lacks {want:?}");
    };
    // Other systems, other depths, a unit outside the grid.
    fails(&Config { systems: vec![1, 2, 3], ..cfg.clone() }, &rs[0], "are not the config's [1, 2, 3]");
    fails(&Config { depths: vec![1, 10], ..cfg.clone() }, &rs[0], "3 values for the config's 2 depths");
    fails(&Config { seeds: vec![7], ..cfg.clone() }, &rs[0], "is not one of the config's grid");
    // Impossible values.
    let mut r = rs[0].clone();
    r.systems[2].control[4].summary.score = -5.0;
    fails(&cfg, &r, "systems[2].control[4].summary.score = -5: must be in [0, 1]");
    let mut r = rs[1].clone();
    let c = &mut r.systems[0].control[0].summary;
    c.uplink_delivered = c.uplink_packets + 1;
    fails(&cfg, &r, "systems[0].control[0].summary.uplink_delivered");
    let mut r = rs[0].clone();
    r.systems[1].samples[0].1.delivered = r.systems[1].samples[0].1.attempted + 1;
    fails(&cfg, &r, "systems[1].samples[0]");
    let mut r = rs[0].clone();
    r.systems[3].nrmse[0].values[1] = Some(-1.0);
    fails(&cfg, &r, "systems[3].nrmse[0]");
    let mut r = rs[0].clone();
    r.systems[4].nrmse.retain(|n| n.method != slk_train::experiment::Method::Dmdc);
    fails(&cfg, &r, "the dmdc floor is missing");
    // A control cell of a loop the config does not run (found by the fuzzer: a renamed field
    // took its default M = 1, and the report showed a NaN margin), a second copy of one, a
    // loop without its floor.
    let mut r = rs[0].clone();
    r.systems[0].control[10].summary.packet_inputs = 7;
    fails(
        &cfg,
        &r,
        "systems[0].control[10].summary: M = 7, ack true, tracking true is not one of the config's loops",
    );
    // No bits for the packets sent (found by the fuzzer: a ratio per kbit rendered an infinity).
    let mut r = rs[0].clone();
    r.systems[0].control[0].summary.uplink_bits = 0;
    fails(&cfg, &r, "systems[0].control[0].summary.uplink_bits = 0 for 1004 packets sent");
    let mut r = rs[0].clone();
    r.systems[2].samples[1].1.bits = 3;
    fails(&cfg, &r, "systems[2].samples[1]");
    let mut r = rs[0].clone();
    let again = r.systems[1].control[0].clone();
    r.systems[1].control.push(again);
    fails(&cfg, &r, "a second proposed latent-mpc of the loop M = 10");
    let mut r = rs[0].clone();
    r.systems[0].control.retain(|c| c.method != slk_train::experiment::Method::Dmdc || c.summary.tracking);
    fails(&cfg, &r, "the DMDc floor of the loop M = 10, ack true, tracking false is missing");
}

#[test]
fn unit_files_with_unknown_or_renamed_fields_are_refused() {
    let cfg = config();
    let path = golden().join("units").join(format!("{}.json", units(&cfg)[0].name()));
    let text = std::fs::read_to_string(path).unwrap();
    for (from, to) in
        [("\"packet_inputs\"", "\"packet_|||inputs\""), ("\"beta\"", "\"betta\""), ("\"bits\"", "\"bitz\"")]
    {
        let damaged = text.replacen(from, to, 1);
        assert_ne!(damaged, text);
        let e = serde_json::from_str::<UnitResult>(&damaged).unwrap_err().to_string();
        assert!(e.contains("unknown field"), "{from}: {e}");
    }
}

fn copy_run(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("slk-unit-files-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("units")).unwrap();
    std::fs::copy(golden().join("config.toml"), dir.join("config.toml")).unwrap();
    for e in std::fs::read_dir(golden().join("units")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.join("units").join(p.file_name().unwrap())).unwrap();
    }
    dir
}

#[test]
fn report_refuses_units_that_do_not_match_the_config() {
    let dir = copy_run("report");
    let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let edited = text.replace("systems = [1, 2, 3, 4, 5]", "systems = [1, 2, 3]");
    assert_ne!(edited, text, "the fixture's config lists the five systems");
    std::fs::write(dir.join("config.toml"), edited).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_slk-train")).arg("report").arg(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("does not match the run's config.toml") && stderr.contains("[1, 2, 3]"),
        "{stderr}"
    );
    assert!(!dir.join("report.md").exists(), "nothing rendered");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_diverged_rollout_renders_as_diverged_never_as_nan() {
    // Found by the fuzzer: an NRMSE of `null` (a rollout that left the finite numbers) rendered
    // a NaN margin and a NaN % headline.
    let cfg = config();
    let mut rs = results(&cfg);
    use slk_train::experiment::Method;
    for n in rs[0].systems[0].nrmse.iter_mut() {
        match n.method {
            // Diverged, for a baseline, a floor and the individual model (the L5 table).
            Method::Shared | Method::Persistence | Method::Individual => n.values[0] = None,
            _ => {}
        }
    }
    // A baseline that predicts perfectly: an improvement over it is undefined, not −inf.
    for n in rs[1].systems[0].nrmse.iter_mut().filter(|n| n.method == Method::Shared) {
        n.values[0] = Some(0.0);
    }
    rs[0].check(&cfg).unwrap();
    rs[1].check(&cfg).unwrap();
    let report = slk_train::output::Report::build(&cfg, &rs);
    for text in [report.markdown(), report.details_markdown()] {
        assert!(!text.contains("NaN") && !text.split(|c: char| !c.is_alphanumeric()).any(|w| w == "inf"));
        assert!(text.contains("diverged"));
    }
}
