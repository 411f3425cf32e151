//! The one error type of slk-channel.

/// Everything that can go wrong in slk-channel, naming the bad field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter is out of its valid range or not finite.
    #[error("invalid link parameter `{field}` = {value}: {reason}")]
    InvalidParam {
        /// Name of the offending field, e.g. `bandwidth_hz`.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What the field must satisfy.
        reason: &'static str,
    },
}

/// Result alias of slk-channel.
pub type Result<T> = core::result::Result<T, Error>;

pub(crate) fn check(field: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<f64> {
    if value.is_finite() && ok { Ok(value) } else { Err(Error::InvalidParam { field, value, reason }) }
}

pub(crate) fn positive(field: &'static str, value: f64) -> Result<f64> {
    check(field, value, value > 0.0, "must be finite and > 0")
}
