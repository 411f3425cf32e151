//! The one error type of slk-loop.

/// What can go wrong in a closed loop or an evaluation, naming the field or controller.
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
    /// The data cannot be used (too few transitions, a singular fit, …).
    #[error("data: {0}")]
    Data(String),
    /// The model refused an input.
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
    /// An MPC could not be set up or stepped.
    #[error("MPC: {0}")]
    Mpc(#[from] slk_core::mpc::MpcError),
    /// A controller was asked for without the model it needs.
    #[error("controller {controller}: {reason}")]
    Controller {
        /// The controller.
        controller: &'static str,
        /// What is missing.
        reason: String,
    },
}

/// Result alias of slk-loop.
pub type Result<T> = core::result::Result<T, Error>;
