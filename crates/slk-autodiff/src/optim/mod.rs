//! Optimisers, learning-rate schedules and early stopping.

mod adam;
mod schedule;

pub use adam::{Adam, AdamConfig};
pub use schedule::{Decision, Plateau, Schedule};
