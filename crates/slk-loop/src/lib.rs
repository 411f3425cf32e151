//! The slk closed loop: a plant and its link with every controller (latent MPC, LQR, the DMDc
//! floor), packetised plans with plant-side tracking and episode records; and the evaluation
//! beside honest floors: NRMSE at prediction depths against persistence and DMDc, and the
//! physical check of a model's latent pair against the plant's linearisation.

mod control;
mod episode;
pub mod fleet;
mod nrmse;
mod physics;
mod plant_side;
mod tracking;

pub use control::{
    Actuator, AfterPlan, ControlConfig, ControlSummary, Controller, ControllerKind, EpisodeLog, GoalFrame,
    LOOP_DEPTHS, LatentTarget, LatentWeight, OnLoss, TerminalCost, episode_start, fitted_lqr,
    gauss_newton_target, latent_mpc, loop_prediction_errors, mpc_config, run_control, run_control_goal,
    run_control_recorded, state_mpc,
};
pub use episode::{LoopRecord, LoopSetup, PlantLoop};
pub use fleet::{
    DownlinkPolicy, Fleet, FleetMember, FleetOptions, FleetOutcome, FleetPlants, FrameUse, MemberOutcome,
    run_fleet,
};
pub use nrmse::{
    Dmdc, NrmseRow, NrmseTable, latent_predict, latent_rollout, latent_rollout_at, nrmse, state_range,
};
mod error;

pub use error::{Error, Result};
pub use physics::{LinearCheck, encoder_jacobian, encoder_weight, latent_mpc_gain, linear_check};
pub use plant_side::{LinkedPlant, PlantSide, episode_link, sensor_payload};
pub use tracking::{TrackLaw, Tracker};
