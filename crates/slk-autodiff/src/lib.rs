//! Reverse-mode automatic differentiation for slk: the tape of dense matrix operations, its
//! scalar types and register-blocked kernels (checked against f64 central differences), the
//! parameter store a tape reads, and the optimisers, learning-rate schedules and early stopping
//! that update it.

pub mod gradcheck;
pub(crate) mod kernels;
#[cfg(target_arch = "x86_64")]
mod narrow;
pub mod optim;
mod params;
mod real;
mod tape;

mod error;

pub use error::{Error, Result};
pub use params::{Param, ParamId, ParamStore, uniform_fan_in};
pub use real::Real;
pub use tape::{Act, Op, Tape, Var};
