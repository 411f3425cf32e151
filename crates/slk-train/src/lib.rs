//! The slk experiment: the run's [`config`], the grid of seeded units with the floors they
//! share and resume ([`experiment`]), and the report, plots, MCAP log and atomic files of a run
//! folder ([`output`]); the binary `slk-train` (feature `cli`) runs it.
//!
//! The pieces it runs are their own crates: `slk_autodiff` (the tape and optimisers),
//! `slk_model` (the network and its training) and `slk_loop` (the closed loop and the floors).

pub mod config;
pub mod error;
pub mod experiment;
pub mod output;
