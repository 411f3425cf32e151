//! `slk.Link`: one plant's wireless link (path loss, Rayleigh fading, outage, quantisation)
//! with its ledger.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use slk_channel::{Direction, LinkParams, Outage};

use crate::arrays::floats;
use crate::errors::{invalid, value};

fn direction(d: &str) -> PyResult<Direction> {
    match d {
        "uplink" => Ok(Direction::Uplink),
        "downlink" => Ok(Direction::Downlink),
        other => Err(invalid(format!("`direction` must be \"uplink\" or \"downlink\", got {other:?}"))),
    }
}

/// The link parameters of the keyword dict `params` (fields of the Rust `LinkParams`), the
/// defaults where it is None.
pub(crate) fn link_params(py: Python<'_>, params: Option<&Bound<'_, PyDict>>) -> PyResult<LinkParams> {
    match params {
        Some(d) => {
            // JSON has no NaN or infinity: name a non-finite number's field here.
            for (k, v) in d.iter() {
                if let Ok(x) = v.extract::<f64>()
                    && !x.is_finite()
                {
                    return Err(invalid(format!("link parameter `{k}` must be finite, got {x}")));
                }
            }
            let json = py.import("json")?.call_method1("dumps", (d,))?.extract::<String>()?;
            serde_json::from_str::<LinkParams>(&json).map_err(value("link parameters"))
        }
        None => Ok(LinkParams::default()),
    }
}

/// A TDD wireless link: every sampling period has an uplink and a downlink slot; a packet is
/// delivered when the slot's capacity reaches the target rate. Parameters are docs/link.md's
/// (`slk.Link(snr_db=15.0, seed=0, distance_m=50.0, fading={"kind": "gauss-markov", "rho": 0.9})`).
#[pyclass(module = "slk._slk")]
pub struct Link {
    inner: slk_channel::Link,
}

#[pymethods]
impl Link {
    /// Link(snr_db=15.0, seed=0, **params): any field of the Rust `LinkParams` by keyword.
    #[new]
    #[pyo3(signature = (snr_db = 15.0, seed = None, **params), text_signature = "(snr_db=15.0, seed=0, **params)")]
    fn new(
        py: Python<'_>,
        snr_db: f64,
        seed: Option<&Bound<'_, PyAny>>,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let (lo, hi) = crate::arrays::SEED;
        let seed: u64 = crate::arrays::opt_int_arg(seed, "seed", lo, hi)?.unwrap_or(0);
        if params.is_some_and(|d| d.contains("mean_snr_db").unwrap_or(false)) {
            return Err(invalid("`mean_snr_db` is the `snr_db` argument here: pass snr_db=…"));
        }
        let mut p = link_params(py, params)?;
        p.mean_snr_db = snr_db;
        let inner = slk_channel::Link::new(p, seed).map_err(value("link"))?;
        Ok(Link { inner })
    }

    /// The closed-form outage probability P(C < R) of one slot.
    fn outage_probability(&self) -> f64 {
        Outage::of(self.inner.params()).probability
    }

    /// The parameters as a dict.
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json = serde_json::to_string(self.inner.params()).map_err(value("link parameters"))?;
        py.import("json")?.call_method1("loads", (json,))
    }

    /// Sends `values` in the next slot of `direction`; returns (delivered, the values as the
    /// receiver decodes them after quantisation).
    #[pyo3(signature = (values, direction = "uplink"))]
    fn transmit<'py>(
        &mut self,
        py: Python<'py>,
        values: &Bound<'py, PyAny>,
        direction: &str,
    ) -> PyResult<(bool, Bound<'py, PyArray1<f64>>)> {
        let dir = self::direction(direction)?;
        let f = floats(values, "values")?;
        if f.shape.len() != 1 {
            return Err(invalid(format!("`values` must be one-dimensional, got shape {:?}", f.shape)));
        }
        let mut payload = f.data;
        let out = self.inner.transmit(dir, &mut payload);
        Ok((out.delivered, Array1::from(payload).into_pyarray(py)))
    }

    /// Whether each of the next `n` slots of `direction` delivers (recorded nowhere).
    #[pyo3(signature = (n, direction = "uplink"))]
    fn sample_losses<'py>(
        &mut self,
        py: Python<'py>,
        n: &Bound<'py, PyAny>,
        direction: &str,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let (lo, hi) = crate::arrays::COUNT;
        let n: usize = crate::arrays::int_arg(n, "n", lo, hi)?;
        let dir = self::direction(direction)?;
        if n > 100_000_000 {
            return Err(invalid(format!("`n` must be <= 1e8, got {n}")));
        }
        let inner = &mut self.inner;
        let v: Vec<bool> = py.detach(|| (0..n).map(|_| inner.next_slot(dir).delivered).collect());
        Ok(Array1::from(v).into_pyarray(py))
    }

    /// Packets, values and bits attempted and delivered per direction.
    fn ledger<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json = serde_json::to_string(self.inner.ledger()).map_err(value("ledger"))?;
        py.import("json")?.call_method1("loads", (json,))
    }

    fn __repr__(&self) -> String {
        format!("Link(snr_db={})", self.inner.params().mean_snr_db)
    }
}
