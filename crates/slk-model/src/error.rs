//! The one error type of slk-model.

/// What can go wrong in training a model or reading one back, naming the field or stage.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A training setting is out of range.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What it must satisfy.
        reason: String,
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
    /// An optimiser setting was refused.
    #[error(transparent)]
    Optim(#[from] slk_autodiff::Error),
    /// The trained weights do not make a valid model.
    #[error("model: {0}")]
    Model(#[from] slk_core::ModelError),
    /// The simulator refused something.
    #[error("simulation: {0}")]
    Sim(#[from] slk_sim::Error),
    /// The link refused its parameters or a payload.
    #[error("link: {0}")]
    Link(#[from] slk_channel::Error),
    /// A temporal-logic formula or trace was refused.
    #[error("temporal logic: {0}")]
    Stl(#[from] slk_stl::Error),
}

/// Result alias of slk-model.
pub type Result<T> = core::result::Result<T, Error>;
