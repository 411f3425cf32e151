//! `slk-train report` on arbitrary unit files: any unit file either fails the run folder's
//! check (`UnitResult::check`, what `report` and `--resume` call) or renders a report and its
//! details without a panic and without a NaN or an infinity in the text.
//!
//! The run is the committed quick run of `tests/golden/quick/` cut to system 1. An input whose
//! first byte has its top bit set is a whole unit file (the rest of the input); otherwise it is
//! a change to one of the two committed units: the bytes up to the first 0 walk the unit's JSON
//! tree (each byte picks a child, modulo their number) and the rest, read as JSON, replaces
//! the node reached.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use serde_json::Value;
use slk_train::config::Config;
use slk_train::experiment::{UnitResult, units};
use slk_train::output::Report;

struct Run {
    config: Config,
    units: Vec<Value>,
    results: Vec<UnitResult>,
}

fn run() -> &'static Run {
    static RUN: OnceLock<Run> = OnceLock::new();
    RUN.get_or_init(|| {
        let text = include_str!("../../tests/golden/quick/config.toml")
            .replace("systems = [1, 2, 3, 4, 5]", "systems = [1]");
        let config = Config::from_toml(&text, "config.toml").expect("the golden config reads");
        let files = [
            include_str!("../../tests/golden/quick/units/d2_snr15_seed0_goal0.json"),
            include_str!("../../tests/golden/quick/units/d2_snr15_seed0_goal10.json"),
        ];
        let units: Vec<Value> = files
            .iter()
            .map(|f| {
                let mut v: Value = serde_json::from_str(f).expect("a golden unit reads");
                v["systems"].as_array_mut().expect("systems").truncate(1);
                v
            })
            .collect();
        let results: Vec<UnitResult> =
            units.iter().map(|v| serde_json::from_value(v.clone()).expect("a golden unit parses")).collect();
        for r in &results {
            r.check(&config).expect("a golden unit passes its check");
        }
        Run { config, units, results }
    })
}

fn walk<'a>(mut node: &'a mut Value, path: &[u8]) -> &'a mut Value {
    for &b in path {
        let n = match &*node {
            Value::Array(a) => a.len(),
            Value::Object(o) => o.len(),
            _ => 0,
        };
        if n == 0 {
            break;
        }
        node = match node {
            Value::Array(a) => &mut a[b as usize % n],
            Value::Object(o) => o.values_mut().nth(b as usize % n).expect("index below the length"),
            other => return other,
        };
    }
    node
}

fn has_non_finite(text: &str) -> bool {
    text.contains("NaN") || text.split(|c: char| !c.is_alphanumeric()).any(|w| w == "inf")
}

fuzz_target!(|data: &[u8]| {
    let run = run();
    let Some((&head, rest)) = data.split_first() else { return };
    let parsed: Option<UnitResult> = if head & 0x80 != 0 {
        std::str::from_utf8(rest).ok().and_then(|t| serde_json::from_str(t).ok())
    } else {
        let split = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
        let Ok(new) = serde_json::from_slice::<Value>(&rest[(split + 1).min(rest.len())..]) else { return };
        let mut unit = run.units[usize::from(head) % run.units.len()].clone();
        *walk(&mut unit, &rest[..split]) = new;
        serde_json::from_value(unit).ok()
    };
    let Some(r) = parsed else { return };
    if r.check(&run.config).is_err() {
        return;
    }
    let grid = units(&run.config);
    let at = grid.iter().position(|u| *u == r.unit).expect("a checked unit is one of the grid");
    let mut results = run.results.clone();
    results[at] = r;
    let report = Report::build(&run.config, &results);
    let (main, details) = (report.markdown(), report.details_markdown());
    assert!(!has_non_finite(&main), "the report shows a NaN or an infinity");
    assert!(!has_non_finite(&details), "the details show a NaN or an infinity");
});
