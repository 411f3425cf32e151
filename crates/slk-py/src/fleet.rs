//! `slk.fleet`: the fleet on one shared cell, in one process or piece by piece (a seed's
//! adaptation, one run of a size, scheduler and loop, the assembled folder) for Ray tasks.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use slk_train::config::Config;
use slk_train::experiment::{AdaptedFleet, FleetJob, FleetRun};

use crate::errors::{invalid, py_err, value};

/// The config named by `config`: None for the default (or the quick fleet), a dict of the
/// TOML fields, or TOML text; its `[fleet]` checked too.
fn fleet_config_of(py: Python<'_>, config: Option<&Bound<'_, PyAny>>, quick: bool) -> PyResult<Config> {
    let cfg = match config {
        None if quick => Config::fleet_quick(),
        other => crate::experiment::config_of(py, other, false)?,
    };
    cfg.fleet.validate().map_err(py_err)?;
    Ok(cfg)
}

fn json_of<T: serde::de::DeserializeOwned>(
    py: Python<'_>,
    v: &Bound<'_, PyAny>,
    what: &'static str,
) -> PyResult<T> {
    let text: String = match v.extract::<String>() {
        Ok(t) => t,
        Err(_) if v.is_instance_of::<PyDict>() => {
            py.import("json")?.call_method1("dumps", (v,))?.extract()?
        }
        Err(_) => return Err(invalid(format!("`{what}` must be JSON text or a dict"))),
    };
    serde_json::from_str(&text).map_err(value(what))
}

/// fleet_quick_config() -> str: the `slk-train fleet --quick` configuration as TOML.
#[pyfunction]
pub fn fleet_quick_config() -> String {
    Config::fleet_quick().to_toml()
}

/// fleet_seeds(config) -> str: the config's fleet seeds as a JSON list.
#[pyfunction]
pub fn fleet_seeds(py: Python<'_>, config: &Bound<'_, PyAny>) -> PyResult<String> {
    let cfg = fleet_config_of(py, Some(config), false)?;
    serde_json::to_string(&cfg.fleet.seeds).map_err(py_err)
}

/// fleet_jobs(config=None) -> list[dict]: every run of one seed (`size`, `policy`,
/// `fleet_loop`), in report order.
#[pyfunction]
#[pyo3(signature = (config = None))]
pub fn fleet_jobs<'py>(py: Python<'py>, config: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyAny>> {
    let cfg = fleet_config_of(py, config, false)?;
    let json = serde_json::to_string(&slk_train::experiment::fleet_jobs(&cfg.fleet)).map_err(py_err)?;
    py.import("json")?.call_method1("loads", (json,))
}

/// fleet_adapt(config, seed, threads=0) -> str: draws seed `seed`'s family and adapts every
/// plant (GIL released); returns the adapted fleet as JSON text for [`fleet_run_job`].
#[pyfunction]
#[pyo3(signature = (config, seed, threads = None), text_signature = "(config, seed, threads=0)")]
pub fn fleet_adapt(
    py: Python<'_>,
    config: &Bound<'_, PyAny>,
    seed: &Bound<'_, PyAny>,
    threads: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let seed: u64 = crate::arrays::int_arg(seed, "seed", crate::arrays::SEED.0, crate::arrays::SEED.1)?;
    let threads: usize =
        crate::arrays::opt_int_arg(threads, "threads", 0, slk_train::config::MAX_THREADS as i128)?
            .unwrap_or(0);
    let cfg = fleet_config_of(py, Some(config), false)?;
    if !cfg.fleet.seeds.contains(&seed) {
        return Err(invalid(format!("seed {seed} is not one of the config's fleet.seeds")));
    }
    py.detach(|| slk_train::experiment::adapt_fleet(&cfg, seed, threads))
        .map_err(py_err)
        .and_then(|(a, _)| serde_json::to_string(&a).map_err(py_err))
}

/// fleet_run_job(config, adapted, job) -> str: one fleet run of `job` (a dict of
/// [`fleet_jobs`]) on the adapted fleet (GIL released); returns the run as JSON text.
#[pyfunction]
pub fn fleet_run_job(
    py: Python<'_>,
    config: &Bound<'_, PyAny>,
    adapted: &Bound<'_, PyAny>,
    job: &Bound<'_, PyAny>,
) -> PyResult<String> {
    let cfg = fleet_config_of(py, Some(config), false)?;
    let adapted: AdaptedFleet = json_of(py, adapted, "adapted")?;
    let job: FleetJob = json_of(py, job, "job")?;
    if !slk_train::experiment::fleet_jobs(&cfg.fleet).contains(&job) {
        return Err(invalid("`job` is not one of the config's fleet jobs"));
    }
    py.detach(|| slk_train::experiment::run_fleet_job(&cfg, &adapted, &job))
        .map_err(py_err)
        .and_then(|r| serde_json::to_string(&r).map_err(py_err))
}

/// fleet_assemble(config, adapted, runs, out) -> dict: writes the fleet folder `out` (new or
/// empty) from every seed's adapted fleet and every run (JSON texts or dicts), as
/// `slk-train fleet` writes it but without timings.json; returns capacity.json as a list.
#[pyfunction]
pub fn fleet_assemble<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    adapted: &Bound<'py, PyList>,
    runs: &Bound<'py, PyList>,
    out: PathBuf,
) -> PyResult<Bound<'py, PyAny>> {
    let cfg = fleet_config_of(py, Some(config), false)?;
    let seeds: Vec<(u64, Vec<slk_train::experiment::FleetPlant>)> = adapted
        .iter()
        .map(|a| json_of::<AdaptedFleet>(py, &a, "adapted").map(|a| (a.seed, a.plants)))
        .collect::<PyResult<_>>()?;
    let runs: Vec<FleetRun> = runs.iter().map(|r| json_of(py, &r, "runs")).collect::<PyResult<_>>()?;
    let want = cfg.fleet.seeds.len() * slk_train::experiment::fleet_jobs(&cfg.fleet).len();
    if seeds.len() != cfg.fleet.seeds.len() || runs.len() != want {
        return Err(invalid(format!(
            "need {} adapted seeds and {want} runs, got {} and {}",
            cfg.fleet.seeds.len(),
            seeds.len(),
            runs.len()
        )));
    }
    let result = slk_train::experiment::assemble_fleet(&cfg, seeds, runs);
    let capacity = py
        .detach(|| -> Result<String, slk_train::error::Error> {
            slk_train::output::create_run_dir(&out)?;
            slk_train::output::write_fleet(&out, &cfg, &result, None)?;
            Ok(serde_json::to_string(&slk_train::output::capacity(&result)).expect("the curve serialises"))
        })
        .map_err(py_err)?;
    py.import("json")?.call_method1("loads", (capacity,))
}

/// fleet(config=None, out=None, quick=False, threads=0) -> dict: the fleet experiment in this
/// process into the folder `out` (default runs/fleet-<UTC time>; new or empty), as
/// `slk-train fleet` writes it; returns capacity.json as a list. The GIL is released.
#[pyfunction]
#[pyo3(
    signature = (config = None, out = None, quick = false, threads = None),
    text_signature = "(config=None, out=None, quick=False, threads=0)"
)]
pub fn fleet<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    out: Option<PathBuf>,
    quick: bool,
    threads: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let threads: usize =
        crate::arrays::opt_int_arg(threads, "threads", 0, slk_train::config::MAX_THREADS as i128)?
            .unwrap_or(0);
    if quick && config.is_some() {
        return Err(invalid("give `config` or `quick=True`, not both"));
    }
    let cfg = fleet_config_of(py, config, quick)?;
    let out = out.unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("fleet-{}", slk_train::output::utc_timestamp()))
    });
    let capacity = py
        .detach(|| -> Result<String, slk_train::error::Error> {
            slk_train::output::create_run_dir(&out)?;
            let (result, timings) = slk_train::experiment::run_fleet_experiment(&cfg, threads)?;
            slk_train::output::write_fleet(&out, &cfg, &result, Some(&timings))?;
            Ok(serde_json::to_string(&slk_train::output::capacity(&result)).expect("the curve serialises"))
        })
        .map_err(py_err)?;
    py.import("json")?.call_method1("loads", (capacity,))
}
