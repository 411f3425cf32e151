//! The paper's experiment as a grid of independent, seeded units, and the runner that
//! computes them on every core and resumes from their files.

mod efficiency;
mod fleet;
mod grid;
mod pool;
mod schema;
mod shared;
mod steps;
mod store;
mod unit;

pub use efficiency::{
    EfficiencyPoint, EfficiencyResult, EfficiencySystem, efficiency_cells, efficiency_units, run_efficiency,
};
pub use fleet::{
    AdaptedFleet, AdaptedPlant, FLEET_SCHEMA, Family, FleetConfig, FleetJob, FleetLoop, FleetPlant,
    FleetResult, FleetRun, FleetTimings, LatentFit, adapt_fleet, assemble_fleet, family, fleet_jobs,
    run_fleet_experiment, run_fleet_job,
};
pub use grid::{Method, Unit, units};
pub use schema::{ControlCell, LossCurve, MovedGoal, NrmseCell, Samples, SystemResult, UnitResult};
pub use shared::RunCache;
pub use steps::{Evaluation, PredictionRow, StepSettings, adapt, evaluate, fit, plant_of};
pub use store::{Experiment, Pending, Progress};
pub use unit::{run_unit, run_unit_with};
