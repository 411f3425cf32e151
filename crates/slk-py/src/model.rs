//! `slk.Model` (a `.slk` latent Koopman model: encode, decode, predict on one state or a
//! batch) and `slk.Mpc` (latent MPC on Clarabel).

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use slk_core::ModelError;
use slk_core::mpc::MpcStatus;

use crate::arrays::{rows, vector};
use crate::errors::{file, invalid, py_err, value};
use slk_loop::{ControlConfig, Dmdc, TerminalCost, latent_mpc, mpc_config, state_mpc};

/// Returns a 1-D array when the input was one row, else (m, width).
fn out<'py>(py: Python<'py>, data: Vec<f64>, m: usize, width: usize, batch: bool) -> Bound<'py, PyAny> {
    if batch {
        Array2::from_shape_vec((m, width), data).expect("sizes agree").into_pyarray(py).into_any()
    } else {
        Array1::from(data).into_pyarray(py).into_any()
    }
}

/// The (A, B, K) arrays of [`Model::plant`].
type PlantBlock<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// A trained latent Koopman model (the `.slk` file of slk-core): encoder Ψ, decoder Ψ⁻¹ and
/// the latent dynamics z' = K_A z + K_B u (the LSK block folded in). Arrays are float64; the
/// model computes in float32, as on the device.
#[pyclass(module = "slk._slk", frozen)]
pub struct Model {
    pub(crate) inner: slk_core::Model,
}

impl Model {
    fn map_rows(
        &self,
        data: &[f64],
        m: usize,
        width_in: usize,
        width_out: usize,
        f: impl Fn(&slk_core::Model, &[f32], &mut [f32]) -> Result<(), ModelError>,
    ) -> PyResult<Vec<f64>> {
        let mut o = vec![0f32; width_out];
        let mut i = vec![0f32; width_in];
        let mut res = Vec::with_capacity(m * width_out);
        for r in 0..m {
            for (dst, &src) in i.iter_mut().zip(&data[r * width_in..(r + 1) * width_in]) {
                *dst = src as f32;
            }
            f(&self.inner, &i, &mut o).map_err(|e| invalid(format!("row {r}: {e}")))?;
            res.extend(o.iter().map(|&v| f64::from(v)));
        }
        Ok(res)
    }
}

#[pymethods]
impl Model {
    /// Model.load(path): reads a `.slk` file (OSError subclass if unreadable, ValueError
    /// subclass naming the defect if damaged).
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Model> {
        slk_core::Model::load(&path).map(|inner| Model { inner }).map_err(value("model"))
    }

    /// Model.from_bytes(data): a model from the bytes of a `.slk` file.
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Model> {
        slk_core::Model::from_bytes(data).map(|inner| Model { inner }).map_err(value("model"))
    }

    /// The `.slk` bytes of this model.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.to_bytes())
    }

    /// Writes the model to `path` atomically.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(value("model"))
    }

    /// Writes the model as safetensors to `path` (names and layouts in docs/format.md; a
    /// PyTorch user reads it with `safetensors.torch.load_file`).
    fn to_safetensors(&self, path: std::path::PathBuf) -> PyResult<()> {
        let bytes = slk_model::to_safetensors(&self.inner).map_err(py_err)?;
        slk_train::output::write_atomic(&path, &bytes).map_err(py_err)
    }

    /// Model.from_safetensors(path): a model from safetensors written by `to_safetensors`
    /// (or by hand with its names, shapes and float32).
    #[staticmethod]
    fn from_safetensors(path: std::path::PathBuf) -> PyResult<Model> {
        let bytes = std::fs::read(&path).map_err(|e| file(format!("{}: {e}", path.display())))?;
        slk_model::from_safetensors(&bytes).map(|inner| Model { inner }).map_err(py_err)
    }

    /// State dimension p.
    #[getter]
    fn p(&self) -> usize {
        self.inner.dims().p
    }

    /// Input dimension q.
    #[getter]
    fn q(&self) -> usize {
        self.inner.dims().q
    }

    /// Latent dimension d.
    #[getter]
    fn d(&self) -> usize {
        self.inner.dims().d
    }

    /// Whether the model carries an LSK block.
    #[getter]
    fn has_lsk(&self) -> bool {
        self.inner.has_lsk()
    }

    /// The latent dynamics (K_A (d, d), K_B (d, q)).
    fn koopman<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>) {
        let dims = self.inner.dims();
        let a = self.inner.koopman_a().iter().map(|&v| f64::from(v)).collect();
        let b = self.inner.koopman_b().iter().map(|&v| f64::from(v)).collect();
        (
            Array2::from_shape_vec((dims.d, dims.d), a).expect("d × d").into_pyarray(py),
            Array2::from_shape_vec((dims.d, dims.q), b).expect("d × q").into_pyarray(py),
        )
    }

    /// The decoded controllers' plant block, (A (p, p), B (p, q), K (q, p)), or None: the
    /// full-state model `x' = A x + B u` fitted from the method's data and its LQR gain
    /// (`u = −K (x − x*)`), as the experiment writes it into a method's `.slk` file.
    fn plant<'py>(&self, py: Python<'py>) -> Option<PlantBlock<'py>> {
        let dm = self.inner.dims();
        let (a, b, k) = self.inner.plant()?;
        let m = |v: &[f32], r: usize, c: usize| {
            Array2::from_shape_vec((r, c), v.iter().map(|&x| f64::from(x)).collect())
                .expect("section sizes")
                .into_pyarray(py)
        };
        Some((m(a, dm.p, dm.p), m(b, dm.p, dm.q), m(k, dm.q, dm.p)))
    }

    /// Every weight section by name (`enc_w1` as (p, h1) input-major, …, `x_mean`, `x_std`,
    /// `u_scale`), as float64 arrays.
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        use slk_core::layout::Section;
        let dm = self.inner.dims();
        let d = pyo3::types::PyDict::new(py);
        for s in Section::ALL {
            let v: Vec<f64> = self.inner.section(s).iter().map(|&x| f64::from(x)).collect();
            if v.is_empty() {
                continue;
            }
            let shape = match s {
                Section::EncW1 => Some((dm.p, dm.h1)),
                Section::EncW2 => Some((dm.h1, dm.d)),
                Section::DecW1 => Some((dm.d, dm.h1)),
                Section::DecW2 => Some((dm.h1, dm.p)),
                Section::DA | Section::LA | Section::LB => Some((dm.d, dm.d)),
                Section::DB => Some((dm.d, dm.q)),
                Section::PlantA => Some((dm.p, dm.p)),
                Section::PlantB => Some((dm.p, dm.q)),
                Section::PlantK => Some((dm.q, dm.p)),
                _ => None,
            };
            match shape {
                Some(sh) => d.set_item(
                    s.name(),
                    Array2::from_shape_vec(sh, v).expect("section size").into_pyarray(py),
                )?,
                None => d.set_item(s.name(), Array1::from(v).into_pyarray(py))?,
            }
        }
        Ok(d)
    }

    /// encode(x): z = Ψ(x) for a state (p,) or a batch (m, p).
    fn encode<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let dims = self.inner.dims();
        let (data, m, batch) = rows(x, "x", dims.p)?;
        let r = py.detach(|| self.map_rows(&data, m, dims.p, dims.d, |md, i, o| md.encode(i, o)))?;
        Ok(out(py, r, m, dims.d, batch))
    }

    /// decode(z): x̃ = Ψ⁻¹(z) for a latent (d,) or a batch (m, d).
    fn decode<'py>(&self, py: Python<'py>, z: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let dims = self.inner.dims();
        let (data, m, batch) = rows(z, "z", dims.d)?;
        let r = py.detach(|| self.map_rows(&data, m, dims.d, dims.p, |md, i, o| md.decode(i, o)))?;
        Ok(out(py, r, m, dims.p, batch))
    }

    /// predict(z, u): z' = K_A z + K_B u for a latent (d,) with input (q,), or batches
    /// (m, d) and (m, q).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let dims = self.inner.dims();
        let (d, q) = (dims.d, dims.q);
        crate::arrays::with_rows(z, "z", d, |zd, m, batch| {
            crate::arrays::with_rows(u, "u", q, |ud, mu, _| {
                if mu != m {
                    return Err(invalid(format!("`z` has {m} rows but `u` has {mu}")));
                }
                // Written straight into the result array, in one call without the GIL.
                let res = numpy::PyArray1::<f64>::zeros(py, m * d, false);
                {
                    let mut w = res.readwrite();
                    let o = w.as_slice_mut().map_err(|e| invalid(format!("predict: {e}")))?;
                    py.detach(|| self.inner.predict_rows(zd, ud, o)).map_err(value("predict"))?;
                }
                if batch { Ok(res.reshape([m, d])?.into_any()) } else { Ok(res.into_any()) }
            })
        })
    }

    /// predict_state(x, u): the decoded one-step prediction Ψ⁻¹(K_A Ψ(x) + K_B u) for a state
    /// (p,) with input (q,), or batches.
    fn predict_state<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let z = self.encode(py, x)?;
        let z1 = self.predict(py, &z, u)?;
        self.decode(py, &z1)
    }

    fn __repr__(&self) -> String {
        let d = self.inner.dims();
        format!("Model(p={}, q={}, d={}, h1={}, lsk={})", d.p, d.q, d.d, d.h1, self.inner.has_lsk())
    }
}

fn status_name(s: MpcStatus) -> &'static str {
    match s {
        MpcStatus::Solved => "solved",
        MpcStatus::AlmostSolved => "almost-solved",
        MpcStatus::MaxIterations => "max-iterations",
        MpcStatus::Infeasible => "infeasible",
        MpcStatus::NumericalError => "numerical-error",
    }
}

/// The experiment's closed-loop settings with the caller's overrides, checked by the config's
/// own validator (the horizon cap, positive weights).
fn control_config(
    q_x: Option<&Bound<'_, PyAny>>,
    horizon: Option<&Bound<'_, PyAny>>,
    r: Option<f64>,
    terminal: &str,
) -> PyResult<ControlConfig> {
    let base = ControlConfig::default();
    let (lo, hi) = crate::arrays::COUNT;
    let horizon: Option<usize> = crate::arrays::opt_int_arg(horizon, "horizon", lo, hi)?;
    let q_x = match q_x {
        Some(q) => {
            let v = vector(q, "q_x", 4)?;
            [v[0], v[1], v[2], v[3]]
        }
        None => base.q_x,
    };
    let terminal = match terminal {
        "riccati" => TerminalCost::Riccati,
        "stage" => TerminalCost::Stage,
        other => {
            return Err(invalid(format!(
                "`terminal` must be \"riccati\" or \"stage\", got {:?}",
                other.chars().take(40).collect::<String>()
            )));
        }
    };
    let cfg = ControlConfig {
        q_x,
        horizon: horizon.unwrap_or(base.horizon),
        r: r.unwrap_or(base.r),
        terminal,
        ..base
    };
    cfg.validate().map_err(value("MPC"))?;
    Ok(cfg)
}

/// One solve of `mpc` from `x` with the previous input `u` (the GIL released), as (u, status).
fn solve<'py>(
    py: Python<'py>,
    mpc: &mut slk_core::mpc::Mpc,
    x: &[f64],
    u: &[f64],
) -> PyResult<(Bound<'py, PyArray1<f64>>, &'static str)> {
    let s = py.detach(|| mpc.step(x, u)).map_err(value("MPC"))?;
    Ok((Array1::from(s.u).into_pyarray(py), status_name(s.status)))
}

/// A full-state model `x' = A x + B u` from Python arrays: A (4, 4), B (4,), finite.
fn state_model(a: &Bound<'_, PyAny>, b: &Bound<'_, PyAny>) -> PyResult<Dmdc> {
    let (a, rows_a, _) = rows(a, "a", 4)?;
    if rows_a != 4 {
        return Err(invalid(format!("`a` must have shape (4, 4), got {rows_a} rows")));
    }
    let b = vector(b, "b", 4)?;
    Ok(Dmdc {
        a: [0, 1, 2, 3].map(|i| [a[4 * i], a[4 * i + 1], a[4 * i + 2], a[4 * i + 3]]),
        b: [b[0], b[1], b[2], b[3]],
    })
}

/// A bound on |u| that is not NaN and > 0.
fn input_bound(u_max: f64) -> PyResult<f64> {
    if u_max > 0.0 { Ok(u_max) } else { Err(invalid(format!("`u_max` must be > 0, got {u_max}"))) }
}

/// The experiment's latent MPC on Clarabel: MPC over the model's latent dynamics towards the
/// encoded target.
///
/// `target` is the state (4,) to hold (cart position m, velocity m/s, angle rad, angular
/// velocity rad/s); unset `q_x` (4,), `horizon` and `r` take the experiment's defaults
/// (`slk.default_config()`'s `[control]`); `u_max` bounds |u| (N; None, the default:
/// unbounded); `terminal` is "riccati" (default; "stage" where the model's pair cannot be
/// stabilised) or "stage".
/// `step(z, u_prev)` takes the latent z (d,) and the previous input (q,) and returns the
/// plan's first input (q,, N) and a status: "solved", "almost-solved", "max-iterations",
/// "infeasible" or "numerical-error" (the last three apply the previous input).
#[pyclass(module = "slk._slk")]
pub struct Mpc {
    inner: slk_core::mpc::Mpc,
    d: usize,
    q: usize,
}

#[pymethods]
impl Mpc {
    /// Mpc(model, target, q_x=None, horizon=None, r=None, u_max=None, terminal="riccati").
    #[new]
    #[pyo3(signature = (model, target, q_x = None, horizon = None, r = None, u_max = None, terminal = "riccati"))]
    fn new(
        model: &Model,
        target: &Bound<'_, PyAny>,
        q_x: Option<&Bound<'_, PyAny>>,
        horizon: Option<&Bound<'_, PyAny>>,
        r: Option<f64>,
        u_max: Option<f64>,
        terminal: &str,
    ) -> PyResult<Self> {
        let dims = model.inner.dims();
        if dims.p != 4 {
            return Err(invalid(format!("`model` must have the cart-pole's 4 states, has {}", dims.p)));
        }
        let t = vector(target, "target", 4)?;
        let cfg = control_config(q_x, horizon, r, terminal)?;
        let mpc_cfg = mpc_config(&cfg, input_bound(u_max.unwrap_or(f64::INFINITY))?);
        let inner =
            latent_mpc(&model.inner, &[t[0], t[1], t[2], t[3]], &cfg, mpc_cfg).map_err(value("MPC"))?;
        Ok(Mpc { inner, d: dims.d, q: dims.q })
    }

    /// The terminal weight in use: "riccati" or "stage" (the fallback of a pair that cannot
    /// be stabilised).
    #[getter]
    fn terminal(&self) -> &'static str {
        match self.inner.config().terminal {
            slk_core::mpc::Terminal::Riccati => "riccati",
            _ => "stage",
        }
    }

    /// step(z, u_prev) -> (u, status): one solve from latent `z` (d,), previous input (q,).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
        u_prev: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, &'static str)> {
        let z = vector(z, "z", self.d)?;
        let u = vector(u_prev, "u_prev", self.q)?;
        solve(py, &mut self.inner, &z, &u)
    }

    /// Solves that fell back to the previous input.
    #[getter]
    fn failures(&self) -> u64 {
        self.inner.failures()
    }
}

/// The experiment's decoded-state MPC: Clarabel MPC in state space on `x' = A x + B u` from
/// the decoded latent Ψ⁻¹(z).
///
/// `a` (4, 4) and `b` (4,) come from `slk.fit_state_model` on data that crossed the link;
/// `target` (4,: m, m/s, rad, rad/s), `q_x`, `horizon`, `r`, `u_max` (N), `terminal` and the
/// statuses are `Mpc`'s. `step(z, u_prev)` decodes the latent z (d,) and returns the first
/// input (q,, N) and the status ("solved", "almost-solved", "max-iterations", "infeasible" or
/// "numerical-error"; the last three apply the previous input).
#[pyclass(module = "slk._slk")]
pub struct DecodedMpc {
    inner: slk_core::mpc::Mpc,
    model: slk_core::Model,
}

#[pymethods]
impl DecodedMpc {
    /// DecodedMpc(model, a, b, target, q_x=None, horizon=None, r=None, u_max=None, terminal="riccati").
    #[new]
    #[pyo3(signature = (model, a, b, target, q_x = None, horizon = None, r = None, u_max = None, terminal = "riccati"))]
    #[allow(clippy::too_many_arguments)] // the Python signature
    fn new(
        model: &Model,
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
        q_x: Option<&Bound<'_, PyAny>>,
        horizon: Option<&Bound<'_, PyAny>>,
        r: Option<f64>,
        u_max: Option<f64>,
        terminal: &str,
    ) -> PyResult<Self> {
        if model.inner.dims().p != 4 {
            return Err(invalid(format!(
                "`model` must have the cart-pole's 4 states, has {}",
                model.inner.dims().p
            )));
        }
        let plant = state_model(a, b)?;
        let t = vector(target, "target", 4)?;
        let cfg = control_config(q_x, horizon, r, terminal)?;
        let mpc_cfg = mpc_config(&cfg, input_bound(u_max.unwrap_or(f64::INFINITY))?);
        let inner = state_mpc(&plant, &[t[0], t[1], t[2], t[3]], &cfg, mpc_cfg).map_err(value("MPC"))?;
        Ok(DecodedMpc { inner, model: model.inner.clone() })
    }

    /// step(z, u_prev) -> (u, status): decodes latent `z` (d,) and solves from that state.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
        u_prev: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, &'static str)> {
        let dims = self.model.dims();
        let z: Vec<f32> = vector(z, "z", dims.d)?.iter().map(|&v| v as f32).collect();
        let u = vector(u_prev, "u_prev", dims.q)?;
        let mut x = [0f32; 4];
        self.model.decode(&z, &mut x).map_err(value("decode"))?;
        solve(py, &mut self.inner, &x.map(f64::from), &u)
    }

    /// Solves that fell back to the previous input.
    #[getter]
    fn failures(&self) -> u64 {
        self.inner.failures()
    }
}

/// lqr_gain(a, b, target) -> K (4,): the experiment's `decoded-lqr` gain, the LQR of the
/// full-state model `x' = A x + B u` (A (4, 4), B (4,), e.g. from [`fit_state_model`]) with the
/// data controller's weights, for `u = −K (x − target)`.
#[pyfunction]
pub fn lqr_gain<'py>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    target: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let plant = state_model(a, b)?;
    let t = vector(target, "target", 4)?;
    let lqr = slk_loop::fitted_lqr(&plant, &slk_sim::LqrConfig::default(), [t[0], t[1], t[2], t[3]])
        .map_err(value("lqr_gain"))?;
    Ok(Array1::from(lqr.gain().to_vec()).into_pyarray(py))
}

/// The (A, B) pair of [`fit_state_model`].
type StateModel<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);

/// fit_state_model(states, inputs) -> (A (4, 4), B (4,)): the least-squares full-state model
/// `x' = A x + B u` over one trajectory (states (n+1, 4), inputs (n,)), as the experiment fits
/// the decoded controllers' model (and the DMDc floor's).
#[pyfunction]
pub fn fit_state_model<'py>(
    py: Python<'py>,
    states: &Bound<'py, PyAny>,
    inputs: &Bound<'py, PyAny>,
) -> PyResult<StateModel<'py>> {
    let (x, n_states, _) = rows(states, "states", 4)?;
    let u = crate::arrays::floats(inputs, "inputs")?;
    if u.shape != [n_states.saturating_sub(1)] {
        return Err(invalid(format!(
            "`inputs` must have shape ({},), one per transition of `states`, got {:?}",
            n_states.saturating_sub(1),
            u.shape
        )));
    }
    if x.iter().chain(&u.data).any(|v| !v.is_finite()) {
        return Err(invalid("`states` and `inputs` must be finite"));
    }
    let trajectory = slk_sim::Trajectory {
        states: (0..n_states).map(|k| [x[4 * k], x[4 * k + 1], x[4 * k + 2], x[4 * k + 3]]).collect(),
        inputs: u.data,
    };
    let fit = Dmdc::fit(&[trajectory]).map_err(value("fit_state_model"))?;
    let a = Array2::from_shape_vec((4, 4), fit.a.iter().flatten().copied().collect()).expect("4 × 4");
    Ok((a.into_pyarray(py), Array1::from(fit.b.to_vec()).into_pyarray(py)))
}
