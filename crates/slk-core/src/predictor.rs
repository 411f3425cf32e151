//! The controller's latent estimate: the received latent, or the model's prediction through gaps.

use crate::error::{ModelError, check_len};
use crate::layout::MAX_D;
use crate::model::Model;

/// A latent state estimate that bridges lost packets with the model (docs/control.md step 2).
#[derive(Debug, Clone, PartialEq)]
pub struct Predictor {
    z: [f32; MAX_D],
    d: usize,
    age: u32,
    initialised: bool,
}

impl Predictor {
    /// An estimate for `model`'s latent dimension, empty until the first observation.
    pub fn new(model: &Model) -> Self {
        Predictor { z: [0.0; MAX_D], d: model.dims().d, age: 0, initialised: false }
    }

    /// Starts from a given latent (e.g. the encoded set-point) before anything is received.
    pub fn with_initial(model: &Model, z0: &[f32]) -> Result<Self, ModelError> {
        let mut p = Self::new(model);
        p.observe(z0)?;
        Ok(p)
    }

    /// A received latent replaces the estimate.
    pub fn observe(&mut self, z: &[f32]) -> Result<(), ModelError> {
        check_len("z", z.len(), self.d)?;
        if let Some(index) = z.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::NonFiniteInput { what: "z", index });
        }
        self.z[..self.d].copy_from_slice(z);
        self.age = 0;
        self.initialised = true;
        Ok(())
    }

    /// No packet this period: advance the estimate one step with input `u`.
    pub fn propagate(&mut self, model: &Model, u: &[f32]) -> Result<(), ModelError> {
        let mut next = [0f32; MAX_D];
        model.predict(&self.z[..self.d], u, &mut next[..self.d])?;
        self.z = next;
        self.age = self.age.saturating_add(1);
        Ok(())
    }

    /// The current estimate.
    pub fn estimate(&self) -> &[f32] {
        &self.z[..self.d]
    }

    /// Periods since the last observation (0 right after one).
    pub fn age(&self) -> u32 {
        self.age
    }

    /// Whether anything has been observed (or an initial latent given).
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }
}
