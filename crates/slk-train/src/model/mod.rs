//! The trainable network: parameters, the encoder/decoder/Koopman blocks on the tape, their
//! losses, the normalisation, and the export to a deployable `slk_core::Model`.

mod network;
mod params;
mod tensors;

pub use network::{
    LossVars, LossWeights, LskIds, NetDims, NetIds, NetVars, Normaliser, StateScale, decode, encode,
    goal_gain, koopman_step, phase1_loss, to_core_model, to_core_model_with,
};
pub use params::{Param, ParamId, ParamStore, uniform_fan_in};
pub use tensors::{from_safetensors, to_safetensors};
