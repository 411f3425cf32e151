//! `slk.train`: the experiment of `slk-train`, returning the report as a dict.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use slk_train::config::{Config, DEFAULT_TOML};
use slk_train::experiment::Experiment;

use crate::errors::{file, invalid};

fn train_err(e: slk_train::error::Error) -> PyErr {
    match e {
        slk_train::error::Error::Io { .. } => file(e.to_string()),
        other => invalid(other.to_string()),
    }
}

/// train(config=None, out=None, quick=False, resume=False) -> dict: runs the experiment
/// (config: None for the default, or `quick`; a dict of the TOML fields; or TOML text) into
/// the run folder `out` (default runs/<UTC time>) and returns report.json as a dict. The
/// GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (config = None, out = None, quick = false, resume = false))]
pub fn train<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    out: Option<PathBuf>,
    quick: bool,
    resume: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let cfg = match config {
        None if quick => Config::quick(),
        None => Config::default(),
        Some(c) if c.is_instance_of::<PyDict>() => {
            let json: String = py.import("json")?.call_method1("dumps", (c,))?.extract()?;
            let cfg: Config = serde_json::from_str(&json).map_err(|e| invalid(format!("config: {e}")))?;
            cfg.validate().map_err(train_err)?;
            cfg
        }
        Some(c) => {
            let text: String =
                c.extract().map_err(|_| invalid("`config` must be None, a dict or TOML text"))?;
            Config::from_toml(&text, "config").map_err(train_err)?
        }
    };
    let out = out.unwrap_or_else(|| PathBuf::from("runs").join(slk_train::output::utc_timestamp()));
    let report = py
        .detach(|| -> Result<String, slk_train::error::Error> {
            let exp = Experiment::create(cfg, &out, resume)?;
            let results = exp.run(&|_| {})?;
            let report = slk_train::output::finish_run(&exp, &results)?;
            Ok(serde_json::to_string(&report).expect("the report serialises"))
        })
        .map_err(train_err)?;
    py.import("json")?.call_method1("loads", (report,))
}

/// The default configuration as commented TOML.
#[pyfunction]
pub fn default_config() -> &'static str {
    DEFAULT_TOML
}
