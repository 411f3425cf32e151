//! Seeded models with random weights, for tests, fuzzing seeds, benchmarks and examples.
//! Not a trained model: the numbers mean nothing beyond being valid and reproducible.

use crate::layout::{Dims, Layout, MAX_PARAMS, Section};
use crate::model::Model;

/// SplitMix64: a tiny, well-known generator, enough for reproducible test weights.
#[derive(Debug, Clone)]
pub struct SplitMix(u64);

impl SplitMix {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix(seed)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [−a, a).
    pub fn uniform(&mut self, a: f32) -> f32 {
        let unit = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        (2.0 * unit - 1.0) * a
    }
}

/// A valid model with seeded random weights: Glorot-uniform layers, zero mean and unit scale
/// normalisation (input scale 10), D_A = 0.9 I plus noise, LSK blocks near the identity.
pub fn random_model(dims: Dims, lsk: bool, seed: u64) -> Model {
    let mut rng = SplitMix::new(seed);
    let layout = Layout::new(&dims, lsk, false);
    let mut params = [0f32; MAX_PARAMS];
    let Dims { p, q, d, h1 } = dims;
    for s in Section::ALL {
        let r = layout.range(s);
        let glorot = |fan_in: usize, fan_out: usize| libm::sqrtf(6.0 / (fan_in + fan_out) as f32);
        for (i, v) in params[r].iter_mut().enumerate() {
            *v = match s {
                Section::XMean => 0.0,
                Section::XStd => 1.0,
                Section::UScale => 10.0,
                Section::EncW1 => rng.uniform(glorot(p, h1)),
                Section::EncW2 => rng.uniform(glorot(h1, d)),
                Section::DecW1 => rng.uniform(glorot(d, h1)),
                Section::DecW2 => rng.uniform(glorot(h1, p)),
                Section::EncB1 | Section::EncB2 | Section::DecB1 | Section::DecB2 => rng.uniform(0.1),
                Section::DA => f32::from(u8::from(i / d == i % d)) * 0.9 + rng.uniform(0.05),
                Section::DB => rng.uniform(0.2),
                Section::LA | Section::LB => f32::from(u8::from(i / d == i % d)) + rng.uniform(0.05),
                Section::PlantA | Section::PlantB | Section::PlantK => 0.0,
            };
        }
    }
    let _ = q;
    Model::from_params(dims, lsk, false, layout, params)
        .expect("random weights are finite and scales positive")
}
