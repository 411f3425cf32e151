//! Rust errors as the exceptions of `slk.errors`: `InvalidValue` (a `ValueError`) for bad
//! values, `FileError` (an `OSError`) for files, both subclasses of `slk.SlkError`.

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

static INVALID: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static FILE: PyOnceLock<Py<PyType>> = PyOnceLock::new();

fn class<'py>(
    py: Python<'py>,
    cell: &'static PyOnceLock<Py<PyType>>,
    name: &str,
) -> PyResult<Bound<'py, PyType>> {
    let t = cell.get_or_try_init(py, || -> PyResult<Py<PyType>> {
        let m = py.import("slk.errors")?;
        Ok(m.getattr(name)?.cast_into::<PyType>()?.unbind())
    })?;
    Ok(t.bind(py).clone())
}

/// A `slk.errors.InvalidValue` (subclass of `ValueError` and `slk.SlkError`) with `msg`.
pub fn invalid(msg: impl Into<String>) -> PyErr {
    let msg = msg.into();
    Python::attach(|py| match class(py, &INVALID, "InvalidValue") {
        Ok(t) => PyErr::from_type(t, msg),
        Err(e) => e,
    })
}

/// A `slk.errors.FileError` (subclass of `OSError` and `slk.SlkError`) with `msg`.
pub fn file(msg: impl Into<String>) -> PyErr {
    let msg = msg.into();
    Python::attach(|py| match class(py, &FILE, "FileError") {
        Ok(t) => PyErr::from_type(t, msg),
        Err(e) => e,
    })
}

/// Maps any displayable error to `InvalidValue`, prefixed with where it happened.
pub fn value<E: std::fmt::Display>(what: &'static str) -> impl Fn(E) -> PyErr {
    move |e| invalid(format!("{what}: {e}"))
}
