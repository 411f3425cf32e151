//! Training for slk (SPEC §4): a hand-written reverse-mode autodiff tape, layers and Adam, the
//! DSK phase on the reference plant, and the evaluation of §6 with its honest floors.

pub mod gradcheck;
pub mod real;
pub mod tape;

pub use real::Real;
pub use tape::{Op, Tape, Var};
