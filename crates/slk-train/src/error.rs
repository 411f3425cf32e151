//! The one error type of slk-train.

/// Everything that can go wrong in training and evaluation, naming the field or stage.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A config field is out of range.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What it must satisfy.
        reason: String,
    },
    /// A config file does not parse (unknown field, wrong type, bad TOML).
    #[error("config {path}: {message}")]
    ConfigFile {
        /// The file (or where the text came from).
        path: String,
        /// The parser's message, with the field and position.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The data cannot be used (empty split, too short trajectories, …).
    #[error("data: {0}")]
    Data(String),
    /// The loss became NaN or infinite.
    #[error("training diverged at epoch {epoch}: loss {loss}")]
    Diverged {
        /// Epoch (0-based).
        epoch: usize,
        /// The loss value.
        loss: f64,
    },
    /// The trained weights do not make a valid model.
    #[error("model: {0}")]
    Model(#[from] slk_core::ModelError),
    /// The simulator refused something.
    #[error("simulation: {0}")]
    Sim(#[from] slk_sim::Error),
}

/// Result alias of slk-train.
pub type Result<T> = core::result::Result<T, Error>;
