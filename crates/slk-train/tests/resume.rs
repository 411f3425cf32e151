//! A real `slk-train --quick` run killed with SIGKILL after its first unit, then resumed,
//! gives the same bytes in units/ and in the report as a run that was never interrupted;
//! `slk-train report DIR` re-renders the same bytes from units/; and a damaged unit file is
//! named on stderr and computed again.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_slk-train"))
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("slk-resume-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn listing(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap())
        })
        .collect();
    v.sort();
    v
}

#[test]
fn sigkill_then_resume_is_byte_identical_to_an_uninterrupted_run() {
    let (whole, killed) = (temp("whole"), temp("killed"));
    let st = bin().args(["--quick", "--quiet", "--threads", "1", "--out"]).arg(&whole).status().unwrap();
    assert!(st.success());
    let mut child =
        bin().args(["--quick", "--quiet", "--threads", "1", "--out"]).arg(&killed).spawn().unwrap();
    let start = Instant::now();
    let units = killed.join("units");
    loop {
        let n = std::fs::read_dir(&units).map_or(0, |d| {
            d.filter(|e| e.as_ref().is_ok_and(|e| e.path().extension().is_some_and(|x| x == "json"))).count()
        });
        if n >= 1 {
            break;
        }
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        assert!(start.elapsed() < Duration::from_secs(600), "no unit file after 10 minutes");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SIGKILL: no destructor, no flush, nothing the program can do about it.
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.join("report.md").exists(), "killed before the report");
    let out = bin().args(["--quiet", "--resume", "--out"]).arg(&killed).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(listing(&whole.join("units")), listing(&killed.join("units")));
    for f in ["report.md", "report-details.md", "report.json", "episodes.mcap"] {
        assert!(
            std::fs::read(whole.join(f)).unwrap() == std::fs::read(killed.join(f)).unwrap(),
            "{f} differs"
        );
    }
    // `slk-train report DIR` re-renders the report, plots and log from units/ alone.
    let plots = listing(&whole.join("plots"));
    for f in ["report.md", "report-details.md", "report.json", "episodes.mcap"] {
        std::fs::remove_file(whole.join(f)).unwrap();
    }
    std::fs::remove_dir_all(whole.join("plots")).unwrap();
    let out = bin().arg("report").arg(&whole).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["report.md", "report-details.md", "report.json", "episodes.mcap"] {
        assert!(
            std::fs::read(whole.join(f)).unwrap() == std::fs::read(killed.join(f)).unwrap(),
            "report: {f} differs"
        );
    }
    assert_eq!(listing(&whole.join("plots")), plots, "report: the plots differ");
    // A damaged unit file: named on stderr, computed again, the same bytes come back.
    let victim = std::fs::read_dir(&units)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .unwrap();
    let good = std::fs::read(&victim).unwrap();
    std::fs::write(&victim, &good[..good.len() / 2]).unwrap();
    let out = bin().args(["--quiet", "--resume", "--out"]).arg(&killed).output().unwrap();
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&*victim.file_name().unwrap().to_string_lossy()) && stderr.contains("damaged"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&victim).unwrap(), good);
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&killed).unwrap();
}
