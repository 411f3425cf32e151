//! Golden files of the rendered report: the committed units of a quick run (`slk-train --quick
//! --mcap none`, under `tests/golden/quick/`) render to the committed `report.md` and
//! `report-details.md`, byte for byte. A change that moves the rendering shows here as a diff;
//! after checking it, `SLK_UPDATE_GOLDEN=1 cargo test -p slk-train --test report_golden`
//! writes the new files.

use std::path::{Path, PathBuf};

use slk_train::config::Config;
use slk_train::experiment::{UnitResult, units};
use slk_train::output::Report;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/quick")
}

fn report() -> Report {
    let d = dir();
    let text = std::fs::read_to_string(d.join("config.toml")).unwrap();
    let cfg = Config::from_toml(&text, "config.toml").unwrap();
    let results: Vec<UnitResult> = units(&cfg)
        .iter()
        .map(|u| {
            let path = d.join("units").join(format!("{}.json", u.name()));
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
        })
        .collect();
    Report::build(&cfg, &results)
}

fn check(name: &str, rendered: &str) {
    let path = dir().join(name);
    if std::env::var_os("SLK_UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, rendered).unwrap();
        return;
    }
    let golden = std::fs::read_to_string(&path).unwrap();
    if golden != rendered {
        let first = golden.lines().zip(rendered.lines()).position(|(a, b)| a != b);
        let at = first.unwrap_or(golden.lines().count().min(rendered.lines().count()));
        panic!(
            "{name} differs from its golden file at line {}:\n golden:   {:?}\n rendered: {:?}\n(SLK_UPDATE_GOLDEN=1 rewrites it)",
            at + 1,
            golden.lines().nth(at),
            rendered.lines().nth(at)
        );
    }
}

#[test]
fn the_report_renders_as_its_golden_file() {
    check("report.md", &report().markdown());
}

#[test]
fn the_details_render_as_their_golden_file() {
    check("report-details.md", &report().details_markdown());
}

#[test]
fn the_report_json_reads_back_to_the_same_report() {
    let r = report();
    let back: Report = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(back, r);
}
