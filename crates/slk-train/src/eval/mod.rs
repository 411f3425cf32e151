//! Evaluation: NRMSE at prediction depths beside the persistence and DMDc floors, and the
//! closed loop over the link with every controller.

mod control;
mod nrmse;
mod physics;
mod tracking;

pub use control::{
    Actuator, ControlConfig, ControlSummary, Controller, ControllerKind, EpisodeLog, LOOP_DEPTHS,
    LatentTarget, LatentWeight, OnLoss, TerminalCost, episode_start, gauss_newton_target, latent_mpc,
    loop_prediction_errors, run_control, run_control_recorded,
};
pub use nrmse::{
    Dmdc, NrmseRow, NrmseTable, latent_predict, latent_rollout, latent_rollout_at, nrmse, state_range,
};
pub(crate) use physics::latent_mpc_gain;
pub use physics::{LinearCheck, encoder_jacobian, encoder_weight, least_squares_koopman, linear_check};
pub use tracking::{TrackLaw, Tracker};
