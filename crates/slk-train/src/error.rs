//! The one error type of slk-train.

/// Everything that can go wrong in training and evaluation, naming the field, file or stage.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The worker pool could not start its threads.
    #[error("could not start the worker threads: {0}")]
    Threads(#[source] rayon::ThreadPoolBuildError),
    /// A config field is out of range.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What it must satisfy.
        reason: String,
    },
    /// A field of a user-defined plant of the config is out of range.
    #[error("invalid config `plants[{index}].{field}`: {reason}")]
    InvalidPlant {
        /// The plant's position in `plants`.
        index: usize,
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
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A new run's folder exists already (finish it by resuming, or choose another folder).
    #[error("{} exists; resume it to finish that run, or choose another folder", path.display())]
    RunExists {
        /// The folder.
        path: std::path::PathBuf,
    },
    /// A folder that must be new exists already and is not empty.
    #[error("{} exists and is not empty; choose another folder", path.display())]
    FolderExists {
        /// The folder.
        path: std::path::PathBuf,
    },
    /// `--resume` on a folder that holds a run of another config.
    #[error("{} holds a run of another config; resume it with that config (or start a new folder)", path.display())]
    ConfigMismatch {
        /// The folder.
        path: std::path::PathBuf,
    },
    /// One unit of the grid failed.
    #[error("unit {unit}: {source}")]
    Unit {
        /// The unit's name.
        unit: String,
        /// What went wrong in it.
        source: Box<Error>,
    },
    /// The optimisers' settings were refused.
    #[error(transparent)]
    Autodiff(#[from] slk_autodiff::Error),
    /// Training a model failed.
    #[error(transparent)]
    Learn(#[from] slk_model::Error),
    /// A closed loop or an evaluation failed.
    #[error(transparent)]
    Loop(#[from] slk_loop::Error),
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
    /// A plot could not be drawn.
    #[error("plot {}: {message}", path.display())]
    Plot {
        /// The file.
        path: std::path::PathBuf,
        /// The plotting library's message.
        message: String,
    },
    /// The MCAP log could not be written.
    #[cfg(feature = "mcap")]
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
}

/// Result alias of slk-train.
pub type Result<T> = core::result::Result<T, Error>;
