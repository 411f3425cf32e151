//! The slk model and its training: the encoder/decoder/Koopman network on the autodiff tape,
//! its losses, normalisation and export to a deployable `slk_core::Model` (and safetensors);
//! in [`train`], phase 1 (DSK) with the individual and shared baselines, phase 2 (LSK) with the
//! mined latent rule and its logic loss, the least-squares Koopman refit and the training data
//! received over the link.

mod error;
mod network;
mod tensors;
pub mod train;

use slk_autodiff::{ParamId, ParamStore, uniform_fan_in};

pub use error::{Error, Result};
pub use network::{
    LossVars, LossWeights, LskIds, NetDims, NetIds, NetVars, Normaliser, StateScale, decode, encode,
    goal_gain, koopman_step, phase1_loss, to_core_model, to_core_model_with,
};
pub use tensors::{from_safetensors, to_safetensors};
