//! Training for slk (SPEC §4): a hand-written reverse-mode autodiff tape, layers and Adam, the
//! DSK phase on the reference plant, and the evaluation of §6 with its honest floors.

pub mod adam;
pub mod config;
pub mod control;
pub mod data;
pub mod dsk;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod gradcheck;
pub mod io;
mod kernels;
pub mod link_data;
pub mod lsk;
pub mod mcap_log;
pub mod network;
pub mod params;
pub mod plots;
pub mod real;
pub mod report;
pub mod run;
pub mod tape;

pub use adam::{Adam, AdamConfig};
pub use control::{
    ControlConfig, ControlSummary, ControllerKind, EpisodeLog, run_control, run_control_recorded,
};
pub use dsk::{
    DskConfig, DskOutcome, EpochLog, train_dsk, train_individual, train_individual_linked, train_shared,
};
pub use error::{Error, Result};
pub use eval::{Dmdc, NrmseTable};
pub use link_data::{LinkedData, Received, collect_over_link};
pub use lsk::{LatentRule, LogicGradient, LskConfig, LskOutcome, Normalisation, train_lsk, train_lsk_linked};
pub use real::Real;
pub use tape::{Act, Op, Tape, Var};
