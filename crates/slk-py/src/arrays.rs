//! Array arguments: anything numpy can turn into float64 (lists, float32 or int arrays) is
//! accepted, then the shape and finiteness are checked with a message naming the argument.

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::invalid;

/// A float64 array's data in C order and its shape.
pub struct Floats {
    /// Values, C order.
    pub data: Vec<f64>,
    /// Shape.
    pub shape: Vec<usize>,
}

/// Converts `obj` with `numpy.asarray(obj, dtype=float64)` and checks every value is finite.
pub fn floats(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Floats> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let kwargs = pyo3::types::PyDict::new(py);
    kwargs.set_item("dtype", "float64")?;
    let arr = np
        .call_method("ascontiguousarray", (obj,), Some(&kwargs))
        .map_err(|e| invalid(format!("`{name}` must be an array of numbers: {e}")))?;
    let arr = arr
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(|_| invalid(format!("`{name}` must be a float64 array")))?;
    let ro = arr.readonly();
    let shape = ro.shape().to_vec();
    let data: Vec<f64> = ro.as_slice().map_err(|e| invalid(format!("`{name}`: {e}")))?.to_vec();
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(invalid(format!("`{name}` has a non-finite value ({}) at flat index {i}", data[i])));
    }
    Ok(Floats { data, shape })
}

/// `obj` as float64 rows of width `n`, borrowed (no copy when it already is a C-contiguous
/// float64 array), finiteness checked: calls `f(values, rows, batch)`, `batch` false for
/// shape `(n,)`.
pub fn with_rows<R>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    n: usize,
    f: impl FnOnce(&[f64], usize, bool) -> PyResult<R>,
) -> PyResult<R> {
    let py = obj.py();
    let kwargs = pyo3::types::PyDict::new(py);
    kwargs.set_item("dtype", "float64")?;
    let arr = py
        .import("numpy")?
        .call_method("ascontiguousarray", (obj,), Some(&kwargs))
        .map_err(|e| invalid(format!("`{name}` must be an array of numbers: {e}")))?
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(|_| invalid(format!("`{name}` must be a float64 array")))?;
    let ro = arr.readonly();
    let (m, batch) = match ro.shape() {
        [k] if *k == n => (1, false),
        [m, k] if *k == n => (*m, true),
        s => return Err(invalid(format!("`{name}` must have shape ({n},) or (m, {n}), got {s:?}"))),
    };
    let data = ro.as_slice().map_err(|e| invalid(format!("`{name}`: {e}")))?;
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(invalid(format!("`{name}` has a non-finite value ({}) at flat index {i}", data[i])));
    }
    f(data, m, batch)
}

/// `obj` as a vector of length `n` (shape `(n,)`).
pub fn vector(obj: &Bound<'_, PyAny>, name: &str, n: usize) -> PyResult<Vec<f64>> {
    let f = floats(obj, name)?;
    if f.shape != [n] {
        return Err(invalid(format!("`{name}` must have shape ({n},), got {:?}", f.shape)));
    }
    Ok(f.data)
}

/// `obj` as rows of width `n`: shape `(n,)` is one row (returned flag false), `(m, n)` is m rows.
pub fn rows(obj: &Bound<'_, PyAny>, name: &str, n: usize) -> PyResult<(Vec<f64>, usize, bool)> {
    let f = floats(obj, name)?;
    match f.shape.as_slice() {
        [k] if *k == n => Ok((f.data, 1, false)),
        [m, k] if *k == n => Ok((f.data, *m, true)),
        s => Err(invalid(format!("`{name}` must have shape ({n},) or (m, {n}), got {s:?}"))),
    }
}

/// The integer argument `name` as a `T`: any Python int is taken, and one outside `T`'s range
/// (a negative seed, a horizon of 2**70) is `slk.InvalidValue` naming the argument and the
/// range, never an `OverflowError`.
pub fn int_arg<T: TryFrom<i128>>(obj: &Bound<'_, PyAny>, name: &str, lo: i128, hi: i128) -> PyResult<T> {
    if !obj.is_instance_of::<pyo3::types::PyInt>() {
        let kind = obj.get_type().name().map(|n| n.to_string()).unwrap_or_default();
        return Err(invalid(format!("`{name}` must be an integer, got a {kind}")));
    }
    let out_of_range = || {
        let shown = obj.repr().map(|r| r.to_string()).unwrap_or_default();
        invalid(format!("`{name}` must be an integer in {lo}..={hi}, got {shown}"))
    };
    let v: i128 = obj.extract().map_err(|_| out_of_range())?;
    if !(lo..=hi).contains(&v) {
        return Err(out_of_range());
    }
    T::try_from(v).map_err(|_| out_of_range())
}

/// [`int_arg`] for an optional argument.
pub fn opt_int_arg<T: TryFrom<i128>>(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
    lo: i128,
    hi: i128,
) -> PyResult<Option<T>> {
    obj.map(|o| int_arg(o, name, lo, hi)).transpose()
}

/// A sequence of integer arguments, element `i` checked by [`int_arg`] as `name[i]`.
pub fn int_list<T: TryFrom<i128>>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    lo: i128,
    hi: i128,
) -> PyResult<Vec<T>> {
    let items = obj.try_iter().map_err(|_| invalid(format!("`{name}` must be a sequence of integers")))?;
    items.enumerate().map(|(i, item)| int_arg(&item?, &format!("{name}[{i}]"), lo, hi)).collect()
}

/// The range of a seed (a 64-bit unsigned integer).
pub const SEED: (i128, i128) = (0, u64::MAX as i128);
/// The range of a count or an index.
pub const COUNT: (i128, i128) = (0, usize::MAX as i128);
