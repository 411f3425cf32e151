//! `slk.train`: the experiment of `slk-train`, returning the report as a dict.

use std::path::PathBuf;

use pyo3::prelude::*;
use slk_train::config::{Config, DEFAULT_TOML};
use slk_train::experiment::Experiment;

use crate::errors::py_err;
use crate::experiment::config_of;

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
    let cfg = config_of(py, config, quick)?;
    let out = out.unwrap_or_else(|| PathBuf::from("runs").join(slk_train::output::utc_timestamp()));
    let redone = std::sync::Mutex::new(Vec::new());
    let report = py
        .detach(|| -> Result<String, slk_train::error::Error> {
            let exp = Experiment::create(cfg, &out, resume)?;
            let results = exp.run(&|p| {
                if let Some(why) = &p.redone {
                    redone.lock().expect("no worker panics").push(why.clone());
                }
            })?;
            exp.run_efficiency()?;
            let report = slk_train::output::finish_run(&exp, &results)?;
            Ok(serde_json::to_string(&report).expect("the report serialises"))
        })
        .map_err(py_err)?;
    for why in redone.into_inner().expect("no worker panics") {
        crate::errors::warn(py, &format!("{why}; computed the unit again"))?;
    }
    py.import("json")?.call_method1("loads", (report,))
}

/// The default configuration as commented TOML.
#[pyfunction]
pub fn default_config() -> &'static str {
    DEFAULT_TOML
}

/// The `--quick` configuration (one seed, one depth, few trajectories) as TOML.
#[pyfunction]
pub fn quick_config() -> String {
    Config::quick().to_toml()
}
