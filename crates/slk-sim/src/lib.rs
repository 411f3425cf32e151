//! Cart-pole plants for slk: exact dynamics, RK4 sampling, the paper's five distinct systems,
//! the rule-following LQR data controller and seeded, split data sets (docs/plant.md).
//!
//! ```
//! use slk_sim::{Dataset, DatasetConfig, Scenario};
//! let scenario = Scenario::paper(1)?;
//! let data = Dataset::generate(&scenario, &DatasetConfig { trajectories: 10, ..Default::default() }, 0)?;
//! assert_eq!(data.train[0].states.len(), 252);
//! # Ok::<(), slk_sim::Error>(())
//! ```

pub mod dataset;
pub mod error;
pub mod io;
pub mod lqr;
pub mod physics;
pub mod rng;
pub mod scenario;
pub mod score;
pub mod system;

pub use dataset::{Dataset, DatasetConfig, Trajectory};
pub use error::{Error, Result};
pub use lqr::{Lqr, LqrConfig};
pub use physics::dynamics::State;
pub use physics::params::{CartPoleParams, CartPoleParamsSpec};
pub use physics::plant::{CartPole, SimConfig};
pub use rng::{SimRng, Stream, stream_rng};
pub use scenario::{InitialStateBox, RuleFollower, Scenario};
pub use score::ScoreConfig;
pub use system::System;
