//! Training for slk: a hand-written reverse-mode autodiff tape, Adam, the encoder/decoder/
//! Koopman network, phase 1 (DSK) and phase 2 (LSK) with their baselines, the evaluation
//! beside honest floors, the closed loop over the link, and the experiment that runs them all.
//!
//! Each room is one module and every public item has one path, `slk_train::<room>::Item`:
//! [`autodiff`], [`optim`], [`model`], [`train`], [`eval`], [`experiment`], [`output`], with
//! the run's [`config`] and the crate's [`error`] beside them.

pub mod autodiff;
pub mod config;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod model;
pub mod optim;
pub mod output;
pub mod train;
