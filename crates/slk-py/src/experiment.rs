//! `slk.experiment`: the experiment's units one by one, for running them anywhere (a Ray
//! cluster, a batch queue) and assembling the same run folder as the `slk-train` binary.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use slk_train::config::Config;
use slk_train::experiment::{Experiment, Unit, UnitResult, units};

use crate::errors::{invalid, py_err, value};

/// The config named by `config`: None for the default, a dict of the TOML fields, or TOML text.
pub fn config_of(py: Python<'_>, config: Option<&Bound<'_, PyAny>>, quick: bool) -> PyResult<Config> {
    match config {
        Some(_) if quick => Err(invalid("pass either `config` or `quick=True`, not both")),
        None if quick => Ok(Config::quick()),
        None => Ok(Config::default()),
        Some(c) if c.is_instance_of::<PyDict>() => {
            let json: String = py.import("json")?.call_method1("dumps", (c,))?.extract()?;
            let cfg: Config = serde_json::from_str(&json).map_err(value("config"))?;
            cfg.validate().map_err(py_err)?;
            Ok(cfg)
        }
        Some(c) => {
            let text: String =
                c.extract().map_err(|_| invalid("`config` must be None, a dict or TOML text"))?;
            Config::from_toml(&text, "config").map_err(py_err)
        }
    }
}

fn to_py<'py, T: serde::Serialize>(py: Python<'py>, v: &T) -> PyResult<Bound<'py, PyAny>> {
    let json = serde_json::to_string(v).map_err(py_err)?;
    py.import("json")?.call_method1("loads", (json,))
}

fn unit_of(py: Python<'_>, unit: &Bound<'_, PyAny>) -> PyResult<Unit> {
    let json: String = py.import("json")?.call_method1("dumps", (unit,))?.extract()?;
    serde_json::from_str(&json).map_err(value("unit"))
}

fn result_of(py: Python<'_>, result: &Bound<'_, PyAny>) -> PyResult<UnitResult> {
    let json: String = match result.extract::<String>() {
        Ok(text) => text,
        Err(_) => py.import("json")?.call_method1("dumps", (result,))?.extract()?,
    };
    serde_json::from_str(&json).map_err(value("unit result"))
}

/// experiment_units(config=None) -> list[dict]: every unit of the config's grid, in report
/// order (`latent_dim`, `snr_db`, `seed`, `goal`).
#[pyfunction]
#[pyo3(signature = (config = None))]
pub fn experiment_units<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let cfg = config_of(py, config, false)?;
    to_py(py, &units(&cfg))
}

/// experiment_run_unit(config, unit, models=None) -> str: computes one unit (GIL released)
/// and returns its result as the JSON text the binary writes to `units/`; `models`, when
/// given, is a folder that receives the unit's trained `.slk` files (in a sub-folder named
/// after the unit).
#[pyfunction]
#[pyo3(signature = (config, unit, models = None))]
pub fn experiment_run_unit(
    py: Python<'_>,
    config: &Bound<'_, PyAny>,
    unit: &Bound<'_, PyAny>,
    models: Option<PathBuf>,
) -> PyResult<String> {
    let cfg = config_of(py, Some(config), false)?;
    let unit = unit_of(py, unit)?;
    let index = units(&cfg)
        .iter()
        .position(|u| *u == unit)
        .ok_or_else(|| invalid(format!("unit {} is not one of the config's units", unit.name())))?;
    let record = Experiment::records(&cfg, index);
    py.detach(|| -> Result<String, slk_train::error::Error> {
        if let Some(dir) = &models {
            slk_train::output::create_dir(dir)?;
        }
        let r = slk_train::experiment::run_unit(&cfg, &unit, record, models.as_deref())?;
        Ok(serde_json::to_string(&r).expect("results serialise"))
    })
    .map_err(py_err)
}

/// experiment_prepare(config, out, resume=False) -> list[dict]: creates the run folder `out`
/// (or, with `resume`, checks that its config equals `config`) and returns the units whose
/// files are still missing or damaged.
#[pyfunction]
#[pyo3(signature = (config, out, resume = false))]
pub fn experiment_prepare<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    out: PathBuf,
    resume: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let cfg = config_of(py, Some(config), false)?;
    let exp = Experiment::create(cfg, &out, resume).map_err(py_err)?;
    let pending = exp.pending();
    for (_, why) in &pending.damaged {
        crate::errors::warn(py, &format!("{why}; counted as still to compute"))?;
    }
    let todo: Vec<Unit> = pending.todo.into_iter().map(|(_, u)| u).collect();
    to_py(py, &todo)
}

/// experiment_save_unit(out, result): writes one unit's result (JSON text or dict) atomically
/// into the run folder `out`'s `units/`; the unit must be one of the run's.
#[pyfunction]
pub fn experiment_save_unit(py: Python<'_>, out: PathBuf, result: &Bound<'_, PyAny>) -> PyResult<()> {
    let r = result_of(py, result)?;
    let exp = Experiment::open(&out).map_err(py_err)?;
    exp.save(&r).map_err(py_err)
}

/// experiment_assemble(config, results, out) -> dict: writes `results` (JSON texts or dicts of
/// units) into the run folder `out` (created when new; its config must equal `config`), then
/// the report, plots and MCAP log from every unit's file, as the binary does; returns
/// report.json as a dict. Every unit of the grid must be in `results` or already on disk.
#[pyfunction]
pub fn experiment_assemble<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    results: &Bound<'py, PyList>,
    out: PathBuf,
) -> PyResult<Bound<'py, PyAny>> {
    let cfg = config_of(py, Some(config), false)?;
    let parsed = results.iter().map(|r| result_of(py, &r)).collect::<PyResult<Vec<_>>>()?;
    let resume = out.join("config.toml").exists();
    let report = py
        .detach(|| -> Result<String, slk_train::error::Error> {
            let exp = Experiment::create(cfg, &out, resume)?;
            for r in &parsed {
                exp.save(r)?;
            }
            let all = exp.load_units()?;
            let report = slk_train::output::finish_run(&exp, &all)?;
            Ok(serde_json::to_string(&report).expect("the report serialises"))
        })
        .map_err(py_err)?;
    py.import("json")?.call_method1("loads", (report,))
}
