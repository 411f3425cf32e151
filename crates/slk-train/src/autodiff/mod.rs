//! Reverse-mode automatic differentiation: the tape of dense matrix operations, its scalar
//! types and its register-blocked kernels (gradient checks against f64 differences in tests).

#[cfg(test)]
pub(crate) mod gradcheck;
pub(crate) mod kernels;
#[cfg(target_arch = "x86_64")]
mod narrow;
mod real;
mod tape;

pub use real::Real;
pub use tape::{Act, Op, Tape, Var};
