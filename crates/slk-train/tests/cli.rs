//! The `slk-train` binary: help, the documented config, errors that name the field, a tiny
//! run and its resume, and that an existing run folder is never overwritten.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_slk-train"))
}

fn temp(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("slk-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

#[test]
fn help_and_print_config() {
    let out = bin().arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout).unwrap();
    for flag in ["--config", "--quick", "--out", "--resume", "--seeds", "--snr", "--print-config"] {
        assert!(help.contains(flag), "--help lacks {flag}");
    }
    let out = bin().arg("--print-config").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        slk_train::config::Config::from_toml(&text, "printed").unwrap(),
        slk_train::config::Config::default()
    );
}

#[test]
fn bad_configs_are_errors_that_name_the_field_and_write_nothing() {
    let dir = temp("bad");
    let cases = [
        ("unknown.toml", "trajectorys = 10\n", "trajectorys"),
        ("range.toml", "[control]\nepisodes = 0\n", "control.episodes"),
        ("type.toml", "seeds = \"zero\"\n", "seeds"),
    ];
    for (name, text, field) in cases {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let run = dir.join(format!("run-{name}"));
        let out = bin()
            .args(["--config", path.to_str().unwrap(), "--out", run.to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8(out.stderr).unwrap();
        assert!(err.contains(field), "{name}: {err}");
        assert!(!run.exists(), "{name}: a run folder was made for a bad config");
    }
    let out = bin().args(["--config", "/nonexistent/x.toml"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8(out.stderr).unwrap().contains("/nonexistent/x.toml"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn tiny_run_resumes_and_never_overwrites() {
    let dir = temp("tiny");
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "systems = [1, 2]\nlatent_dims = [2]\nsnr_db = [15.0]\nseeds = [3]\ngoal_weights = [0.0]\ntrajectories = 20\nadapt_fraction = 0.3\ndepths = [1, 10]\n[dsk]\nmax_epochs = 3\n[lsk]\nmax_epochs = 3\nmine_after = 1\n[control]\nepisodes = 1\n",
    )
    .unwrap();
    let run = dir.join("run");
    let out = bin()
        .args(["--config", cfg.to_str().unwrap(), "--out", run.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(report.contains("persistence") && report.contains("dmdc"));
    // Running into the same folder again is refused and changes nothing.
    let out =
        bin().args(["--config", cfg.to_str().unwrap(), "--out", run.to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8(out.stderr).unwrap().contains("--resume"));
    assert_eq!(std::fs::read_to_string(run.join("report.md")).unwrap(), report);
    // --resume keeps the finished unit and rewrites the report from it.
    std::fs::remove_file(run.join("report.md")).unwrap();
    let out = bin().args(["--resume", "--out", run.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8(out.stderr).unwrap().contains("(from disk)"));
    let again = std::fs::read_to_string(run.join("report.md")).unwrap();
    // Only the compute-time line may differ.
    let strip = |s: &str| s.lines().filter(|l| !l.contains("Units took")).collect::<Vec<_>>().join("\n");
    assert_eq!(strip(&again), strip(&report));
    std::fs::remove_dir_all(&dir).unwrap();
}
