//! `slk.stl`: parse signal temporal logic, robustness (exact and smooth) as numpy signals,
//! their gradients, and the online monitor.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use slk_stl::{Params, Ties, Trace};

use crate::arrays::{floats, vector};
use crate::errors::{invalid, value};

fn trace(signals: &Bound<'_, PyDict>) -> PyResult<Trace> {
    let mut cols = Vec::new();
    for (k, v) in signals.iter() {
        let name: String = k.extract().map_err(|_| invalid("trace keys must be signal names (str)"))?;
        let f = floats(&v, &name)?;
        if f.shape.len() != 1 {
            return Err(invalid(format!("signal `{name}` must be one-dimensional, got shape {:?}", f.shape)));
        }
        cols.push((name, f.data));
    }
    Trace::new(cols).map_err(value("trace"))
}

fn params(p: Option<&Bound<'_, PyDict>>) -> PyResult<Params> {
    let mut out = Params::new();
    if let Some(d) = p {
        for (k, v) in d.iter() {
            let name: String = k.extract().map_err(|_| invalid("parameter names must be str"))?;
            let x: f64 = v.extract().map_err(|_| invalid(format!("parameter `{name}` must be a number")))?;
            if !x.is_finite() {
                return Err(invalid(format!("parameter `{name}` must be finite, got {x}")));
            }
            out = out.with(name, x);
        }
    }
    Ok(out)
}

fn grads<'py>(py: Python<'py>, tr: &Trace, g: Vec<Vec<f64>>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, col) in tr.names().iter().zip(g) {
        d.set_item(name, Array1::from(col).into_pyarray(py))?;
    }
    Ok(d)
}

/// A parsed STL formula (`slk.stl.parse("always[0,10](x > 0)")`).
#[pyclass(module = "slk._slk", frozen)]
pub struct Formula {
    inner: slk_stl::Formula,
}

/// parse(text) -> Formula; a syntax error raises `InvalidValue` with the byte offset.
#[pyfunction]
pub fn parse(text: &str) -> PyResult<Formula> {
    slk_stl::parse(text).map(|inner| Formula { inner }).map_err(value("STL"))
}

#[pymethods]
impl Formula {
    /// Robustness at every time index, for a trace given as {signal name: 1-D array}.
    #[pyo3(signature = (trace, params = None))]
    fn robustness<'py>(
        &self,
        py: Python<'py>,
        trace: &Bound<'py, PyDict>,
        params: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (tr, p) = (self::trace(trace)?, self::params(params)?);
        let r = py.detach(|| slk_stl::robustness(&self.inner, &tr, &p)).map_err(value("robustness"))?;
        Ok(Array1::from(r).into_pyarray(py))
    }

    /// Smooth robustness (soft min/max of `temperature`) at every time index.
    #[pyo3(signature = (trace, temperature, params = None))]
    fn smooth_robustness<'py>(
        &self,
        py: Python<'py>,
        trace: &Bound<'py, PyDict>,
        temperature: f64,
        params: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (tr, p) = (self::trace(trace)?, self::params(params)?);
        let r = py
            .detach(|| slk_stl::smooth_robustness(&self.inner, &tr, &p, temperature))
            .map_err(value("smooth robustness"))?;
        Ok(Array1::from(r).into_pyarray(py))
    }

    /// (ρ, {signal: ∂ρ/∂signal}) of the smooth robustness at time index `at`.
    #[pyo3(signature = (trace, temperature, at = 0, params = None))]
    fn smooth_gradient<'py>(
        &self,
        py: Python<'py>,
        trace: &Bound<'py, PyDict>,
        temperature: f64,
        at: usize,
        params: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<(f64, Bound<'py, PyDict>)> {
        let (tr, p) = (self::trace(trace)?, self::params(params)?);
        let (rho, g) = slk_stl::smooth_gradient(&self.inner, &tr, &p, temperature, at)
            .map_err(value("smooth gradient"))?;
        Ok((rho, grads(py, &tr, g)?))
    }

    /// (ρ, {signal: sub-gradient}) of the exact robustness at `at` (ties to the first sample).
    #[pyo3(signature = (trace, at = 0, params = None))]
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        trace: &Bound<'py, PyDict>,
        at: usize,
        params: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<(f64, Bound<'py, PyDict>)> {
        let (tr, p) = (self::trace(trace)?, self::params(params)?);
        let (rho, g) =
            slk_stl::robustness_gradient(&self.inner, &tr, &p, at, Ties::First).map_err(value("gradient"))?;
        Ok((rho, grads(py, &tr, g)?))
    }

    fn __str__(&self) -> String {
        self.inner.to_string()
    }

    fn __repr__(&self) -> String {
        format!("slk.stl.parse({:?})", self.inner.to_string())
    }
}

/// Online monitor: push samples one at a time; values become final once their windows have
/// passed, and `pending()` bounds the first value still open.
#[pyclass(module = "slk._slk")]
pub struct Monitor {
    inner: Option<slk_stl::Monitor>,
    width: usize,
}

#[pymethods]
impl Monitor {
    /// Monitor(formula, signals, params=None): samples carry one value per name in `signals`.
    #[new]
    #[pyo3(signature = (formula, signals, params = None))]
    fn new(formula: &Formula, signals: Vec<String>, params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let p = self::params(params)?;
        let width = signals.len();
        let inner = slk_stl::Monitor::new(&formula.inner, &signals, &p).map_err(value("monitor"))?;
        Ok(Monitor { inner: Some(inner), width })
    }

    /// Pushes one sample; returns how many time indices became final.
    fn push(&mut self, sample: &Bound<'_, PyAny>) -> PyResult<usize> {
        let s = vector(sample, "sample", self.width)?;
        let m = self.inner.as_mut().ok_or_else(|| invalid("the monitor is finished"))?;
        m.push(&s).map_err(value("monitor"))
    }

    /// The final robustness values so far, for time indices 0, 1, ….
    fn values<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = self.inner.as_ref().ok_or_else(|| invalid("the monitor is finished"))?;
        Ok(Array1::from(m.values().to_vec()).into_pyarray(py))
    }

    /// (index, lower, upper) of the first value not yet final, or None.
    fn pending(&self) -> PyResult<Option<(usize, f64, f64)>> {
        let m = self.inner.as_ref().ok_or_else(|| invalid("the monitor is finished"))?;
        Ok(m.pending().map(|(k, (lo, hi))| (k, lo, hi)))
    }

    /// Ends the stream and returns every value (windows cut at the end, as offline).
    fn finish<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = self.inner.take().ok_or_else(|| invalid("the monitor is finished"))?;
        Ok(Array1::from(m.finish()).into_pyarray(py))
    }
}
