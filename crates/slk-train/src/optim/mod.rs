//! Optimisers and learning-rate schedules.

mod adam;

pub use adam::{Adam, AdamConfig};
