//! Python bindings of slk (README.md): the extension module `slk._slk`, re-exported by the
//! Python package `slk`. Arrays are float64 numpy arrays in and out; Rust errors become the
//! package's exceptions (`slk.SlkError` and its `ValueError`/`OSError` subclasses); no panic
//! crosses the boundary; long work releases the GIL.

use pyo3::prelude::*;

mod arrays;
mod env;
mod errors;
mod experiment;
mod fleet;
mod link;
mod model;
mod sim;
mod stl;
mod train;

/// The extension module.
#[pymodule]
fn _slk(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_class::<sim::CartPole>()?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_class::<link::Link>()?;
    m.add_class::<stl::Formula>()?;
    m.add_class::<stl::Monitor>()?;
    m.add_function(wrap_pyfunction!(stl::parse, m)?)?;
    m.add_class::<model::Model>()?;
    m.add_class::<model::Mpc>()?;
    m.add_class::<model::DecodedMpc>()?;
    m.add_function(wrap_pyfunction!(model::fit_state_model, m)?)?;
    m.add_function(wrap_pyfunction!(model::lqr_gain, m)?)?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(train::default_config, m)?)?;
    m.add_function(wrap_pyfunction!(train::quick_config, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment_units, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment_run_unit, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment_prepare, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment_save_unit, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment_assemble, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::fleet, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::fleet_quick_config, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::fleet_jobs, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::fleet_seeds, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::fleet_adapt, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::fleet_run_job, m)?)?;
    m.add_function(wrap_pyfunction!(fleet::fleet_assemble, m)?)?;
    m.add_class::<env::LinkedPlants>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
