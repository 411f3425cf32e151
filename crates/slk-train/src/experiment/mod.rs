//! The paper's experiment as a grid of independent, seeded units, and the runner that
//! computes them on every core and resumes from their files.

mod unit;

pub use unit::{
    ControlCell, Experiment, LossCurve, Method, NrmseCell, Progress, Samples, SystemResult, Unit, UnitResult,
    run_unit, units,
};
