//! Evaluation: NRMSE at prediction depths beside the persistence and DMDc floors, and the
//! closed loop over the link with every controller.

mod control;
mod nrmse;

pub use control::{
    ControlConfig, ControlSummary, ControllerKind, EpisodeLog, OnLoss, TerminalCost, run_control,
    run_control_recorded,
};
pub use nrmse::{Dmdc, NrmseRow, NrmseTable, latent_predict, nrmse, state_range};
