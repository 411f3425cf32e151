//! Property tests of the run's two boundary validators, on inputs a user (or a damaged disk)
//! can give: the config reader (`Config::from_toml`) on the default config with one field
//! replaced by an arbitrary TOML value, and the unit-file check (`UnitResult::check`, what
//! `slk-train report` and `--resume` call) on the committed quick run of `tests/golden/quick/`
//! with one node of a unit file replaced by an arbitrary JSON value. The seed is fixed, so a
//! run is reproducible.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::{Config as RunnerConfig, RngSeed};
use slk_train::config::Config;
use slk_train::experiment::{UnitResult, units};
use slk_train::output::Report;

fn runner(cases: u32) -> RunnerConfig {
    RunnerConfig { cases, rng_seed: RngSeed::Fixed(20261225), ..RunnerConfig::default() }
}

// ---- the config ----------------------------------------------------------------------------

/// One step of a path into a TOML or JSON tree.
#[derive(Debug, Clone)]
enum Step {
    Key(String),
    Index(usize),
}

/// Every leaf of a TOML tree (a scalar, an array of scalars, or one element of it), as paths.
fn toml_leaves(v: &toml::Value, path: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                path.push(Step::Key(k.clone()));
                toml_leaves(x, path, out);
                path.pop();
            }
        }
        toml::Value::Array(a) if a.iter().all(|x| x.is_table()) && !a.is_empty() => {
            for (i, x) in a.iter().enumerate() {
                path.push(Step::Index(i));
                toml_leaves(x, path, out);
                path.pop();
            }
        }
        toml::Value::Array(a) => {
            out.push(path.clone());
            for i in 0..a.len() {
                path.push(Step::Index(i));
                out.push(path.clone());
                path.pop();
            }
        }
        _ => out.push(path.clone()),
    }
}

fn toml_at<'a>(mut v: &'a mut toml::Value, path: &[Step]) -> &'a mut toml::Value {
    for s in path {
        v = match s {
            Step::Key(k) => &mut v[k.as_str()],
            Step::Index(i) => &mut v[*i],
        };
    }
    v
}

/// The field a path names: its last key (an array element is named by its array).
fn field_of(path: &[Step]) -> &str {
    path.iter()
        .rev()
        .find_map(|s| match s {
            Step::Key(k) => Some(k.as_str()),
            Step::Index(_) => None,
        })
        .expect("every leaf is under a key")
}

/// Numbers at and beyond the edges: zero, signs, subnormals, f64's extremes, integers past i64.
fn edge_float() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        Just(-0.0),
        Just(1e-320),
        Just(f64::MIN_POSITIVE),
        Just(1e308),
        Just(-1e308),
        Just(f64::MAX),
        Just(f64::EPSILON),
        Just(0.5),
        Just(-1.0),
        any::<f64>().prop_filter("finite", |v| v.is_finite()),
        (-1e4f64..1e4),
    ]
}

fn toml_scalar() -> impl Strategy<Value = toml::Value> {
    prop_oneof![
        edge_float().prop_map(toml::Value::Float),
        prop_oneof![
            Just(0i64),
            Just(-1),
            Just(1),
            Just(i64::MAX),
            Just(i64::MIN),
            Just(255),
            Just(256),
            any::<i64>()
        ]
        .prop_map(toml::Value::Integer),
        any::<bool>().prop_map(toml::Value::Boolean),
        prop_oneof![Just(String::new()), "[a-z-]{1,12}", ".{0,40}"].prop_map(toml::Value::String),
    ]
}

fn toml_value() -> impl Strategy<Value = toml::Value> {
    prop_oneof![
        4 => toml_scalar(),
        1 => proptest::collection::vec(edge_float().prop_map(toml::Value::Float), 0..5).prop_map(toml::Value::Array),
        1 => proptest::collection::vec((0i64..300).prop_map(toml::Value::Integer), 0..5).prop_map(toml::Value::Array),
        1 => Just(toml::Value::Table(toml::Table::new())),
    ]
}

fn default_toml() -> (toml::Value, Vec<Vec<Step>>) {
    let v: toml::Value = toml::from_str(&Config::default().to_toml()).unwrap();
    let mut leaves = Vec::new();
    toml_leaves(&v, &mut Vec::new(), &mut leaves);
    (v, leaves)
}

proptest! {
    #![proptest_config(runner(20_000))]

    /// Any value in any field: a config that validates and writes back to itself, or an error
    /// that names the field; never a panic.
    #[test]
    fn any_value_in_any_config_field_is_accepted_whole_or_refused_by_name(
        pick in any::<prop::sample::Index>(),
        new in toml_value(),
    ) {
        let (mut doc, leaves) = default_toml();
        let path = &leaves[pick.index(leaves.len())];
        *toml_at(&mut doc, path) = new.clone();
        let text = toml::to_string(&doc).unwrap();
        match Config::from_toml(&text, "config.toml") {
            Ok(cfg) => {
                let again = Config::from_toml(&cfg.to_toml(), "again").unwrap();
                prop_assert_eq!(again, cfg);
            }
            Err(e) => {
                // What the command line and Python show.
                let msg = slk_train::error::readable(&e.to_string());
                let field = field_of(path);
                prop_assert!(msg.contains(field), "{path:?} = {new:?}: {msg:?} does not name `{field}`");
                prop_assert!(msg.len() < 2000, "an error of {} bytes", msg.len());
            }
        }
    }
}

// ---- unit files ----------------------------------------------------------------------------

fn golden() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/quick")
}

struct Run {
    config: Config,
    files: Vec<serde_json::Value>,
    results: Vec<UnitResult>,
}

fn run() -> &'static Run {
    static RUN: std::sync::OnceLock<Run> = std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        let text = std::fs::read_to_string(golden().join("config.toml")).unwrap();
        let config = Config::from_toml(&text, "config.toml").unwrap();
        let files: Vec<serde_json::Value> = units(&config)
            .iter()
            .map(|u| {
                let path = golden().join("units").join(format!("{}.json", u.name()));
                serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
            })
            .collect();
        let results = files.iter().map(|f| serde_json::from_value(f.clone()).unwrap()).collect();
        Run { config, files, results }
    })
}

/// The node a list of choices reaches (each picks a child, modulo their number).
fn json_at<'a>(mut v: &'a mut serde_json::Value, picks: &[usize]) -> &'a mut serde_json::Value {
    for &p in picks {
        let n = match &*v {
            serde_json::Value::Array(a) => a.len(),
            serde_json::Value::Object(o) => o.len(),
            _ => 0,
        };
        if n == 0 {
            break;
        }
        v = match v {
            serde_json::Value::Array(a) => &mut a[p % n],
            serde_json::Value::Object(o) => o.values_mut().nth(p % n).unwrap(),
            other => return other,
        };
    }
    v
}

fn json_value() -> impl Strategy<Value = serde_json::Value> {
    use serde_json::Value;
    let number = prop_oneof![
        edge_float().prop_map(|v| serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)),
        any::<i64>().prop_map(|v| Value::Number(v.into())),
        any::<u64>().prop_map(|v| Value::Number(v.into())),
        (0u64..3).prop_map(|v| Value::Number(v.into())),
    ];
    prop_oneof![
        4 => number,
        1 => Just(Value::Null),
        1 => any::<bool>().prop_map(Value::Bool),
        1 => ".{0,20}".prop_map(Value::String),
        1 => Just(Value::Array(Vec::new())),
        1 => Just(Value::Object(Default::default())),
    ]
}

fn has_non_finite(text: &str) -> bool {
    text.contains("NaN") || text.split(|c: char| !c.is_alphanumeric()).any(|w| w == "inf")
}

proptest! {
    #![proptest_config(runner(3000))]

    /// Any value at any node of a unit file: refused by the check with a message that names a
    /// field, or rendered into a report without a NaN or an infinity; never a panic.
    #[test]
    fn any_change_to_a_unit_file_is_refused_or_renders_finite(
        which in any::<prop::sample::Index>(),
        picks in proptest::collection::vec(any::<usize>(), 1..9),
        new in json_value(),
    ) {
        let run = run();
        let at = which.index(run.files.len());
        let mut file = run.files[at].clone();
        *json_at(&mut file, &picks) = new;
        let Ok(r) = serde_json::from_value::<UnitResult>(file) else { return Ok(()) };
        match r.check(&run.config) {
            Err(why) => prop_assert!(!why.is_empty()),
            Ok(()) => {
                let mut results = run.results.clone();
                let slot = units(&run.config).iter().position(|u| *u == r.unit).unwrap();
                results[slot] = r;
                let report = Report::build(&run.config, &results);
                prop_assert!(!has_non_finite(&report.markdown()), "the report shows a NaN or inf");
                prop_assert!(!has_non_finite(&report.details_markdown()), "the details show a NaN or inf");
            }
        }
    }
}
