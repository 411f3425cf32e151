//! `slk.LinkedPlants`: many cart-poles, each with its own wireless link in the loop, stepped
//! in one call — the core of the Gymnasium environments in `slk.gym` (docs/python-tools.md).
//!
//! Each plant is a [`slk_loop::LinkedPlant`], the plant end of the experiment's closed loop
//! driven by the agent: the sensor sends the state (or the model's latent) on the uplink; the
//! observation is what arrived, or the last value that did, with a flag; the agent's input goes
//! down the downlink, and the actuator holds its last input when the packet is lost; the plant
//! steps with the experiment's process noise. The reward is the paper's control score spread
//! over the steps, so an episode's return is its score.

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use slk_channel::LinkParams;
use slk_loop::LinkedPlant;
use slk_sim::{RuleFollower, Scenario, State};

use crate::arrays::{COUNT, SEED, floats, int_list, opt_int_arg};
use crate::errors::{invalid, value};
use crate::model::Model;

type Rows<'py> = Bound<'py, PyArray2<f64>>;
type Column<'py, T> = Bound<'py, PyArray1<T>>;
/// A step's observations, rewards, terminations and truncations.
type Stepped<'py> = (Rows<'py>, Column<'py, f64>, Column<'py, bool>, Column<'py, bool>);

/// Many plants of one kind, each with its own seeded link: reset and stepped as a batch.
#[pyclass(module = "slk._slk")]
pub struct LinkedPlants {
    scenario: Scenario,
    rf: RuleFollower,
    params: LinkParams,
    /// The model whose latent the sensor sends (the state without one).
    sensor: Option<Box<slk_core::Model>>,
    downlink: bool,
    slots: Vec<Option<LinkedPlant>>,
}

impl LinkedPlants {
    fn width(&self) -> usize {
        self.sensor.as_ref().map_or(4, |m| m.dims().d)
    }

    /// Row `i` of the observation: what was seen, then 1.0 if it arrived this period.
    fn observe(&self, slot: &LinkedPlant, row: &mut [f64]) {
        let (seen, arrived) = slot.observation();
        let w = seen.len();
        row[..w].copy_from_slice(seen);
        row[w] = if arrived { 1.0 } else { 0.0 };
    }

    /// The score's share of state `x` at sample `k` of the episode.
    fn reward(&self, k: usize, x: &State) -> f64 {
        self.scenario.score.share(k, x, self.scenario.system.beta)
    }

    fn slot(&self, i: usize) -> PyResult<&LinkedPlant> {
        self.slots[i].as_ref().ok_or_else(|| invalid(format!("plant {i} has not been reset")))
    }
}

#[pymethods]
impl LinkedPlants {
    /// LinkedPlants(n=1, system=1, snr_db=15.0, model=None, downlink=True, link=None): `n`
    /// plants (a paper id, or a plant dict / TOML text), each with a link of mean SNR
    /// `snr_db` (other link fields in the dict `link`); the sensor sends the state, or with
    /// `model` (a `Model`) its latent; `downlink=False` applies the inputs without a link.
    #[new]
    #[pyo3(
        signature = (n = None, system = None, snr_db = 15.0, model = None, downlink = true, link = None),
        text_signature = "(n=1, system=None, snr_db=15.0, model=None, downlink=True, link=None)"
    )]
    fn new(
        py: Python<'_>,
        n: Option<&Bound<'_, PyAny>>,
        system: Option<&Bound<'_, PyAny>>,
        snr_db: f64,
        model: Option<PyRef<'_, Model>>,
        downlink: bool,
        link: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let n: usize = opt_int_arg(n, "n", 1, 1_000_000)?.unwrap_or(1);
        if !snr_db.is_finite() {
            return Err(invalid(format!("`snr_db` must be finite, got {snr_db}")));
        }
        let scenario = match system {
            Some(s) => crate::sim::scenario(s)?,
            None => Scenario::paper(1).map_err(value("plant"))?,
        };
        let rf = scenario.rule_follower().map_err(value("plant"))?;
        let mut params = crate::link::link_params(py, link)?;
        params.mean_snr_db = snr_db;
        params.validate().map_err(value("link"))?;
        let sensor = match model {
            None => None,
            Some(m) => {
                let d = m.inner.dims();
                if d.p != 4 || d.q != 1 {
                    return Err(invalid(format!(
                        "`model` must have p = 4 states and q = 1 input, got p = {}, q = {}",
                        d.p, d.q
                    )));
                }
                Some(Box::new(m.inner.clone()))
            }
        };
        let slots = (0..n).map(|_| None).collect();
        Ok(LinkedPlants { scenario, rf, params, sensor, downlink, slots })
    }

    /// Number of plants.
    #[getter]
    fn n(&self) -> usize {
        self.slots.len()
    }

    /// Width of an observation row: the values sent (4 states or d latents) and the flag.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.width() + 1
    }

    /// The input bound |u| ≤ u_max (N).
    #[getter]
    fn u_max(&self) -> f64 {
        self.rf.plant.u_max()
    }

    /// Periods per episode (the episode is truncated after them).
    #[getter]
    fn steps(&self) -> usize {
        self.scenario.steps
    }

    /// The rule's target β (m) and the score's position tolerance around it (m).
    #[getter]
    fn target(&self) -> (f64, f64) {
        (self.scenario.system.beta, self.scenario.score.position_tol)
    }

    /// The pole's length l (m).
    #[getter]
    fn pole_length(&self) -> f64 {
        self.scenario.system.params.length()
    }

    /// reset(seeds, indices=None) -> ndarray (len(seeds), obs_dim): starts a new episode on
    /// each plant of `indices` (default all, in order) with its seed: episode 0 of the
    /// experiment's closed loop with `[control] seed` = seed (its initial state, process noise
    /// and link draws), and the first observation is the initial state's trip over the uplink.
    #[pyo3(signature = (seeds, indices = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: &Bound<'py, PyAny>,
        indices: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let seeds: Vec<u64> = int_list(seeds, "seeds", SEED.0, SEED.1)?;
        let indices: Option<Vec<usize>> =
            indices.map(|i| int_list(i, "indices", COUNT.0, COUNT.1)).transpose()?;
        let indices = indices.unwrap_or_else(|| (0..self.slots.len()).collect());
        if seeds.len() != indices.len() {
            return Err(invalid(format!(
                "`seeds` must have one seed per plant reset ({}), got {}",
                indices.len(),
                seeds.len()
            )));
        }
        let m = self.obs_dim();
        let mut obs = Array2::zeros((indices.len(), m));
        for (row, (&i, &seed)) in indices.iter().zip(&seeds).enumerate() {
            if i >= self.slots.len() {
                return Err(invalid(format!(
                    "`indices[{row}]` = {i} is not a plant (n = {})",
                    self.slots.len()
                )));
            }
            let slot =
                LinkedPlant::start(&self.scenario, &self.params, self.sensor.as_deref(), self.downlink, seed)
                    .map_err(value("reset"))?;
            self.observe(&slot, obs.row_mut(row).as_slice_mut().expect("rows are contiguous"));
            self.slots[i] = Some(slot);
        }
        Ok(obs.into_pyarray(py))
    }

    /// step(actions) -> (obs (n, obs_dim), reward (n,), terminated (n,), truncated (n,)): one
    /// period of every plant under its input (N; saturated at ±u_max). A plant whose state
    /// leaves the finite numbers terminates; every plant is truncated after `steps` periods.
    /// Stepping a plant past the end of its episode is an error: reset it first. The plants
    /// of `skip` are not stepped (their row is their current observation, reward 0).
    #[pyo3(signature = (actions, skip = None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        skip: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Stepped<'py>> {
        let skip: Option<Vec<usize>> = skip.map(|s| int_list(s, "skip", COUNT.0, COUNT.1)).transpose()?;
        let n = self.slots.len();
        let a = floats(actions, "actions")?;
        if a.data.len() != n || a.shape.iter().filter(|&&s| s != 1).count() > 1 {
            return Err(invalid(format!(
                "`actions` must hold one input per plant ({n}), got shape {:?}",
                a.shape
            )));
        }
        if let Some(i) = a.data.iter().position(|u| !u.is_finite()) {
            return Err(invalid(format!("`actions[{i}]` must be finite, got {}", a.data[i])));
        }
        let mut stepped = vec![true; n];
        for (j, &i) in skip.iter().flatten().enumerate() {
            *stepped
                .get_mut(i)
                .ok_or_else(|| invalid(format!("`skip[{j}]` = {i} is not a plant (n = {n})")))? = false;
        }
        for i in (0..n).filter(|&i| stepped[i]) {
            let s = self.slot(i)?;
            if s.failed() || s.period() >= self.scenario.steps {
                return Err(invalid(format!("plant {i}'s episode has ended; reset it first")));
            }
        }
        let m = self.obs_dim();
        let mut slots = std::mem::take(&mut self.slots);
        let this = &*self;
        let outcome = py.detach(|| -> slk_loop::Result<_> {
            let mut obs = Array2::zeros((n, m));
            let (mut reward, mut term, mut trunc) =
                (Array1::zeros(n), Array1::from_elem(n, false), Array1::from_elem(n, false));
            for (i, cell) in slots.iter_mut().enumerate() {
                // Only a skipped plant may never have been reset (checked above).
                let Some(s) = cell.as_mut() else { continue };
                if !stepped[i] {
                    this.observe(s, obs.row_mut(i).as_slice_mut().expect("rows are contiguous"));
                    continue;
                }
                if s.period() == 0 {
                    reward[i] += this.reward(0, s.state());
                }
                if s.step(&this.rf.plant, this.sensor.as_deref(), a.data[i])? {
                    reward[i] += this.reward(s.period(), s.state());
                } else {
                    term[i] = true;
                }
                trunc[i] = !s.failed() && s.period() >= this.scenario.steps;
                this.observe(s, obs.row_mut(i).as_slice_mut().expect("rows are contiguous"));
            }
            Ok((obs, reward, term, trunc))
        });
        self.slots = std::mem::take(&mut slots);
        let (obs, reward, term, trunc) = outcome.map_err(value("encode"))?;
        Ok((obs.into_pyarray(py), reward.into_pyarray(py), term.into_pyarray(py), trunc.into_pyarray(py)))
    }

    /// The true states (n, 4) and the inputs the actuators apply (n,), for inspection.
    fn states<'py>(&self, py: Python<'py>) -> PyResult<(Rows<'py>, Column<'py, f64>)> {
        let n = self.slots.len();
        let mut x = Array2::zeros((n, 4));
        let mut u = Array1::zeros(n);
        for i in 0..n {
            let s = self.slot(i)?;
            for j in 0..4 {
                x[(i, j)] = s.state()[j];
            }
            u[i] = s.applied();
        }
        Ok((x.into_pyarray(py), u.into_pyarray(py)))
    }

    fn __repr__(&self) -> String {
        format!(
            "LinkedPlants(n={}, system={}, snr_db={})",
            self.slots.len(),
            self.scenario.system.id,
            self.params.mean_snr_db
        )
    }
}
