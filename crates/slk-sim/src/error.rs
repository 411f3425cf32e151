//! The one error type of slk-sim.

/// Everything that can go wrong in slk-sim, naming the bad field or position.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter is out of its valid range or not finite.
    #[error("invalid parameter `{field}` = {value}: {reason}")]
    InvalidParam {
        /// Name of the offending field, e.g. `pole_mass`.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What the field must satisfy.
        reason: &'static str,
    },
    /// A system number outside 1..=5.
    #[error("unknown system {0}: the paper's systems are numbered 1 to 5")]
    UnknownSystem(u8),
    /// The discrete Riccati iteration did not converge.
    #[error("Riccati iteration did not converge in {iterations} iterations (last change {last_change:e})")]
    RiccatiNotConverged {
        /// Iterations performed.
        iterations: usize,
        /// Max-abs change of P at the last iteration.
        last_change: f64,
    },
    /// A state or input became non-finite during simulation.
    #[error("simulation diverged at step {step}: non-finite state")]
    Diverged {
        /// Sample index at which the state stopped being finite.
        step: usize,
    },
    /// A trajectory's arrays do not have matching lengths.
    #[error("trajectory {index}: {states} states but {inputs} inputs (need states = inputs + 1)")]
    TrajectoryShape {
        /// Index of the trajectory in its data set.
        index: usize,
        /// Number of states.
        states: usize,
        /// Number of inputs.
        inputs: usize,
    },
    /// A trajectory holds a non-finite value.
    #[error("trajectory {index}: non-finite value at sample {sample}")]
    NonFinite {
        /// Index of the trajectory in its data set.
        index: usize,
        /// Sample index of the first bad value.
        sample: usize,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {message}")]
    Io {
        /// The file concerned.
        path: String,
        /// What the OS said.
        message: String,
    },
    /// JSON (de)serialisation failed.
    #[error("json: {0}")]
    Json(String),
}

impl From<serde_json::Error> for Error {
    fn from(e: serde_json::Error) -> Self {
        Error::Json(e.to_string())
    }
}

/// Result alias of slk-sim.
pub type Result<T> = core::result::Result<T, Error>;

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive(field: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::InvalidParam { field, value, reason: "must be finite and > 0" })
    }
}

/// Checks that `value` is finite and non-negative.
pub(crate) fn non_negative(field: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(Error::InvalidParam { field, value, reason: "must be finite and >= 0" })
    }
}

/// Checks that `value` is finite.
pub(crate) fn finite(field: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::InvalidParam { field, value, reason: "must be finite" })
    }
}
