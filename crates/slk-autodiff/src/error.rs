//! The one error type of slk-autodiff.

/// What can go wrong in the optimisers' settings, naming the field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A setting is out of range.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What it must satisfy.
        reason: String,
    },
}

/// Result alias of slk-autodiff.
pub type Result<T> = core::result::Result<T, Error>;
