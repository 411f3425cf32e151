//! Rust errors as the exceptions of `slk`: `InvalidValue` (a `ValueError`) for bad values,
//! `FileError` (an `OSError`) for files, both subclasses of `slk.SlkError`. The classes are
//! made when the extension module initialises, so raising one can never fail to import.

use pyo3::exceptions::{PyException, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

static SLK: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static INVALID: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static FILE: PyOnceLock<Py<PyType>> = PyOnceLock::new();

fn make<'py>(py: Python<'py>, name: &str, bases: Bound<'py, PyTuple>, doc: &str) -> PyResult<Py<PyType>> {
    let ns = PyDict::new(py);
    ns.set_item("__doc__", doc)?;
    ns.set_item("__module__", "slk.errors")?;
    let t = py.get_type::<PyType>().call1((name, bases, ns))?;
    Ok(t.cast_into::<PyType>()?.unbind())
}

/// Creates the three classes and adds them to the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let slk = SLK.get_or_try_init(py, || {
        make(
            py,
            "SlkError",
            PyTuple::new(py, [py.get_type::<PyException>()])?,
            "Base class of every error slk raises.",
        )
    })?;
    let invalid = INVALID.get_or_try_init(py, || {
        let bases = PyTuple::new(py, [slk.bind(py).clone(), py.get_type::<PyValueError>()])?;
        make(
            py,
            "InvalidValue",
            bases,
            "A bad value: wrong shape or dtype, a NaN, a bad formula, a damaged model file, a bad config.",
        )
    })?;
    let file = FILE.get_or_try_init(py, || {
        let bases = PyTuple::new(py, [slk.bind(py).clone(), py.get_type::<PyOSError>()])?;
        make(py, "FileError", bases, "A file could not be read or written.")
    })?;
    m.add("SlkError", slk.bind(py))?;
    m.add("InvalidValue", invalid.bind(py))?;
    m.add("FileError", file.bind(py))?;
    Ok(())
}

fn raise(cell: &'static PyOnceLock<Py<PyType>>, msg: String) -> PyErr {
    let msg = slk_train::error::readable(&msg);
    Python::attach(|py| match cell.get(py) {
        Some(t) => PyErr::from_type(t.bind(py).clone(), msg),
        // Unreachable once the module is initialised; a plain ValueError rather than a panic.
        None => PyValueError::new_err(msg),
    })
}

/// A `slk.InvalidValue` (subclass of `ValueError` and `slk.SlkError`) with `msg`.
pub fn invalid(msg: impl Into<String>) -> PyErr {
    raise(&INVALID, msg.into())
}

/// A `slk.FileError` (subclass of `OSError` and `slk.SlkError`) with `msg`.
pub fn file(msg: impl Into<String>) -> PyErr {
    raise(&FILE, msg.into())
}

/// Every error of the crates slk binds, on its way to becoming a Python exception: files
/// become `FileError`, everything else `InvalidValue`, with the message of the source.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A model file or a model call (slk-core).
    #[error(transparent)]
    Model(#[from] slk_core::ModelError),
    /// The latent MPC (slk-core).
    #[error(transparent)]
    Mpc(#[from] slk_core::mpc::MpcError),
    /// A plant, its data or its controller (slk-sim).
    #[error(transparent)]
    Sim(#[from] slk_sim::Error),
    /// The link (slk-channel).
    #[error(transparent)]
    Channel(#[from] slk_channel::Error),
    /// A formula, trace or monitor (slk-stl).
    #[error(transparent)]
    Stl(#[from] slk_stl::Error),
    /// The closed loop and its controllers (slk-loop).
    #[error(transparent)]
    Loop(#[from] slk_loop::Error),
    /// A model's training or its safetensors file (slk-model).
    #[error(transparent)]
    Learn(#[from] slk_model::Error),
    /// Training, the experiment and its files (slk-train).
    #[error(transparent)]
    Train(#[from] slk_train::error::Error),
    /// JSON handed between Python and Rust.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// TOML text from Python.
    #[error(transparent)]
    Toml(#[from] toml::de::Error),
    /// Any of these, with where it happened.
    #[error("{what}: {source}")]
    In {
        /// The call or argument.
        what: &'static str,
        /// The error.
        source: Box<Error>,
    },
}

impl Error {
    /// Whether the error is about a file (read, write, create), not a value.
    fn is_file(&self) -> bool {
        match self {
            Error::Model(slk_core::ModelError::Io { .. })
            | Error::Sim(slk_sim::Error::Io { .. })
            | Error::Train(slk_train::error::Error::Io { .. })
            | Error::Train(slk_train::error::Error::FolderExists { .. }) => true,
            Error::In { source, .. } => source.is_file(),
            _ => false,
        }
    }
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        // A run folder that exists: say how to finish it in Python's words.
        if let Error::Train(slk_train::error::Error::RunExists { path }) = &e {
            return file(format!(
                "{} exists; pass resume=True to finish that run, or choose another folder",
                path.display()
            ));
        }
        if e.is_file() { file(e.to_string()) } else { invalid(e.to_string()) }
    }
}

/// Converts any bound crate's error to the package's exception, prefixed with where it happened.
pub fn value<E: Into<Error>>(what: &'static str) -> impl Fn(E) -> PyErr {
    move |e| Error::In { what, source: Box::new(e.into()) }.into()
}

/// Converts any bound crate's error to the package's exception.
pub fn py_err<E: Into<Error>>(e: E) -> PyErr {
    e.into().into()
}

/// Issues a Python `UserWarning` with `message` (shown once per place by Python's filters).
pub fn warn(py: Python<'_>, message: &str) -> PyResult<()> {
    let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
    let text = std::ffi::CString::new(message.replace('\0', " ")).expect("no NUL left");
    PyErr::warn(py, &category, &text, 1)
}
