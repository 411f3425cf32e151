//! `slk.CartPole` and `slk.simulate`: the paper's plants and batch rule-following rollouts.

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use slk_sim::{Dataset, DatasetConfig, Scenario};

use crate::arrays::vector;
use crate::errors::{invalid, py_err, value};

/// The plant named by `system`: a paper id (int), or a user-defined plant as a dict or TOML
/// text with the fields of a config's `[[plants]]` table.
pub(crate) fn scenario(system: &Bound<'_, PyAny>) -> PyResult<Scenario> {
    if let Ok(id) = system.extract::<u8>() {
        return Scenario::paper(id).map_err(value("system"));
    }
    let spec: slk_train::config::PlantSpec = if let Ok(d) = system.cast::<PyDict>() {
        // JSON has no NaN or infinity: name a non-finite number's field here.
        for (k, v) in d.iter() {
            if let Ok(x) = v.extract::<f64>()
                && !x.is_finite()
            {
                return Err(invalid(format!("system.{k}: must be finite, got {x}")));
            }
        }
        let json: String = system.py().import("json")?.call_method1("dumps", (d,))?.extract()?;
        serde_json::from_str(&json).map_err(value("system"))?
    } else if let Ok(text) = system.extract::<String>() {
        toml::from_str(&text).map_err(value("system"))?
    } else {
        return Err(invalid("`system` must be a paper id (1–5), a dict or TOML text of one plant"));
    };
    spec.scenario(0, slk_train::config::PLANT_ID_BASE).map_err(py_err)
}

/// One of the paper's cart-pole systems (1–5): the true plant (RK4, zero-order hold, input
/// saturation) and its rule-following LQR.
#[pyclass(module = "slk._slk", frozen)]
pub struct CartPole {
    scenario: Scenario,
    rf: slk_sim::RuleFollower,
}

#[pymethods]
impl CartPole {
    /// CartPole(system=1): the paper's system `system` (1 is the reference), or a plant of
    /// one's own as a dict or TOML text (the fields of a config's `[[plants]]` table).
    #[new]
    #[pyo3(signature = (system = None))]
    fn new(system: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let scenario = match system {
            Some(s) => scenario(s)?,
            None => Scenario::paper(1).map_err(value("plant"))?,
        };
        let rf = scenario.rule_follower().map_err(value("plant"))?;
        Ok(CartPole { scenario, rf })
    }

    /// The system's id (1–5; 101 for a plant of one's own).
    #[getter]
    fn system(&self) -> u8 {
        self.scenario.system.id
    }

    /// The rule's target cart position β (m).
    #[getter]
    fn beta(&self) -> f64 {
        self.scenario.system.beta
    }

    /// The input bound |u| ≤ u_max (N).
    #[getter]
    fn u_max(&self) -> f64 {
        self.rf.plant.u_max()
    }

    /// Sampling period τ (s).
    #[getter]
    fn tau(&self) -> f64 {
        self.rf.plant.config().tau
    }

    /// The set-point [β, 0, 0, 0].
    fn setpoint<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from(self.scenario.setpoint().to_vec()).into_pyarray(py)
    }

    /// One sampling period from state `x` (p, v, θ, ω) under input `u` (N, saturated).
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        if !u.is_finite() {
            return Err(invalid(format!("`u` must be finite, got {u}")));
        }
        let x = vector(x, "x", 4)?;
        let next = self.rf.plant.try_step(&[x[0], x[1], x[2], x[3]], u).map_err(value("CartPole.step"))?;
        Ok(Array1::from(next.to_vec()).into_pyarray(py))
    }

    /// The LQR gain K of the rule follower, u = −K (x − x*).
    fn lqr_gain<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from(self.rf.lqr.gain().to_vec()).into_pyarray(py)
    }

    /// The exact discrete-time linearisation (A, B) at the upright equilibrium.
    fn linearize<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>) {
        let (a, b) = self.rf.plant.linearize_upright();
        let a = Array2::from_shape_fn((4, 4), |(i, j)| a[(i, j)]);
        (a.into_pyarray(py), Array1::from(b.iter().copied().collect::<Vec<_>>()).into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!("CartPole(system={})", self.scenario.system.id)
    }
}

/// simulate(system, trajectories, seed=0, explore=True) -> dict with `states` (n, T+1, 4)
/// and `inputs` (n, T): rule-following episodes from the initial-state distribution, the
/// same trajectories as the Rust data sets of that seed.
#[pyfunction]
#[pyo3(signature = (system, trajectories, seed = None, explore = true), text_signature = "(system, trajectories, seed=0, explore=True)")]
pub fn simulate<'py>(
    py: Python<'py>,
    system: &Bound<'py, PyAny>,
    trajectories: &Bound<'py, PyAny>,
    seed: Option<&Bound<'py, PyAny>>,
    explore: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (lo, hi) = crate::arrays::COUNT;
    let trajectories: usize = crate::arrays::int_arg(trajectories, "trajectories", lo, hi)?;
    let (lo, hi) = crate::arrays::SEED;
    let seed: u64 = crate::arrays::opt_int_arg(seed, "seed", lo, hi)?.unwrap_or(0);
    // 252 states × 4 values and 251 inputs of 8 bytes, held twice (data set and arrays).
    const MAX_TRAJECTORIES: usize = 20_000;
    if trajectories == 0 || trajectories > MAX_TRAJECTORIES {
        let gb = trajectories as f64 * (252.0 * 4.0 + 251.0) * 8.0 * 2.0 / 1e9;
        return Err(invalid(format!(
            "`trajectories` must be in 1..={MAX_TRAJECTORIES} (about 0.4 GB), got {trajectories} \
             (about {gb:.1} GB); simulate in chunks with distinct seeds for more"
        )));
    }
    let s = scenario(system)?;
    let cfg = DatasetConfig { trajectories, train_frac: 1.0, validation_frac: 0.0, explore };
    let data = py.detach(|| Dataset::generate(&s, &cfg, seed)).map_err(value("simulate"))?;
    let t = data.train[0].inputs.len();
    let states = Array3::from_shape_fn((trajectories, t + 1, 4), |(i, k, j)| data.train[i].states[k][j]);
    let inputs = Array2::from_shape_fn((trajectories, t), |(i, k)| data.train[i].inputs[k]);
    let out = PyDict::new(py);
    out.set_item("states", states.into_pyarray(py))?;
    out.set_item("inputs", inputs.into_pyarray(py))?;
    Ok(out)
}
