//! The deployable slk model (docs/method.md–§5): the `.slk` file format, the encoder Ψ, decoder Ψ⁻¹ and
//! latent Koopman prediction with no allocation after loading, latent packet framing, and (feature
//! `mpc`) latent model-predictive control on Clarabel.
//!
//! Builds as `#![no_std]` with `--no-default-features`; `alloc` adds `Model::to_bytes`, `std` adds
//! files and `std::error::Error`. Arithmetic is f32 only, in a fixed order of operations (the
//! sigmoid's exponential is our own, `exp.rs`), so a model gives the same bits on a host, in its
//! AVX2 build and on a microcontroller with an IEEE single-precision FPU.
//!
//! ```
//! use slk_core::{Dims, Model};
//! # let model = slk_core::testing::random_model(Dims { p: 4, q: 1, d: 2, h1: 32 }, false, 1);
//! # let bytes = model.to_bytes();
//! let model = Model::from_bytes(&bytes)?;
//! let (mut z, mut z_next, mut x_hat) = ([0f32; 2], [0f32; 2], [0f32; 4]);
//! model.encode(&[0.1, 0.0, 0.02, 0.0], &mut z)?;
//! model.predict(&z, &[1.5], &mut z_next)?;
//! model.decode(&z_next, &mut x_hat)?;
//! # Ok::<(), slk_core::ModelError>(())
//! ```

#![cfg_attr(not(feature = "std"), no_std)]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod crc;
pub mod error;
mod exp;
pub mod format;
pub mod layout;
pub mod model;
pub mod packet;
pub mod predictor;
#[doc(hidden)]
pub mod testing;

#[cfg(feature = "mpc")]
pub mod mpc;

pub use error::ModelError;
pub use layout::{Dims, Section};
pub use model::{Model, ModelParts};
pub use predictor::Predictor;
