//! Dimensions, capacities and the order of the model's parameter sections (file and memory).

use crate::error::ModelError;

/// Largest state dimension p this build holds.
pub const MAX_P: usize = 16;
/// Largest input dimension q.
pub const MAX_Q: usize = 4;
/// Largest latent dimension d.
pub const MAX_D: usize = 16;
/// Largest hidden width h1.
pub const MAX_H1: usize = 128;
/// Largest number of stored parameters (weights and statistics), 16 KiB of f32.
pub const MAX_PARAMS: usize = 4096;

/// Model dimensions: state p, input q, latent d, hidden width h1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Dims {
    /// State dimension.
    pub p: usize,
    /// Input dimension.
    pub q: usize,
    /// Latent dimension.
    pub d: usize,
    /// Hidden width of encoder and decoder.
    pub h1: usize,
}

impl Dims {
    /// Checks each dimension against this build's capacity.
    pub fn validate(&self) -> Result<(), ModelError> {
        for (field, value, max) in
            [("p", self.p, MAX_P), ("q", self.q, MAX_Q), ("d", self.d, MAX_D), ("h1", self.h1, MAX_H1)]
        {
            if value == 0 || value > max {
                return Err(ModelError::BadDimension { field, value, max });
            }
        }
        Ok(())
    }

    /// Number of stored parameters, with or without the LSK block and the plant block.
    pub fn param_count(&self, lsk: bool, plant: bool) -> usize {
        Section::ALL.iter().filter(|s| s.present(lsk, plant)).map(|s| s.len(self)).sum()
    }
}

/// One block of parameters, in file order.
///
/// Layer weights are stored input-major: `w[i * n_out + o]` is the weight from input `i` to
/// output `o` (the transpose of the row-major `out × in` matrix), so a layer runs as one
/// contiguous multiply-add per input. Koopman matrices are row-major `d × d` / `d × q`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Section {
    /// State means (p).
    XMean,
    /// State standard deviations (p), > 0.
    XStd,
    /// Input scales (q), > 0: the networks see `u / u_scale`.
    UScale,
    /// Encoder first layer weights (p inputs × h1 outputs, input-major).
    EncW1,
    /// Encoder first layer bias (h1).
    EncB1,
    /// Encoder second layer weights (h1 inputs × d outputs, input-major).
    EncW2,
    /// Encoder second layer bias (d).
    EncB2,
    /// Decoder first layer weights (d inputs × h1 outputs, input-major).
    DecW1,
    /// Decoder first layer bias (h1).
    DecB1,
    /// Decoder second layer weights (h1 inputs × p outputs, input-major).
    DecW2,
    /// Decoder second layer bias (p).
    DecB2,
    /// DSK state matrix D_A (d × d).
    DA,
    /// DSK input matrix D_B (d × q), acting on the scaled input.
    DB,
    /// LSK state adapter L_A (d × d), optional block.
    LA,
    /// LSK input adapter L_B (d × d), optional block.
    LB,
    /// The decoded controllers' full-state model, state matrix A (p × p, row-major), optional
    /// plant block: `x' = A x + B u`, fitted from the method's own training data.
    PlantA,
    /// Its input matrix B (p × q, row-major), in physical input units.
    PlantB,
    /// Its LQR gain K (q × p, row-major): `u = −K (x − x*)`, what the actuator tracks with.
    PlantK,
}

impl Section {
    /// Every section in file order.
    pub const ALL: [Section; 18] = [
        Section::XMean,
        Section::XStd,
        Section::UScale,
        Section::EncW1,
        Section::EncB1,
        Section::EncW2,
        Section::EncB2,
        Section::DecW1,
        Section::DecB1,
        Section::DecW2,
        Section::DecB2,
        Section::DA,
        Section::DB,
        Section::LA,
        Section::LB,
        Section::PlantA,
        Section::PlantB,
        Section::PlantK,
    ];

    /// Number of values in this section for `dims`.
    pub fn len(self, dims: &Dims) -> usize {
        let Dims { p, q, d, h1 } = *dims;
        match self {
            Section::XMean | Section::XStd | Section::DecB2 => p,
            Section::UScale => q,
            Section::EncW1 => h1 * p,
            Section::EncB1 | Section::DecB1 => h1,
            Section::EncW2 | Section::DecW1 => d * h1,
            Section::EncB2 => d,
            Section::DecW2 => p * h1,
            Section::DA | Section::LA | Section::LB => d * d,
            Section::DB => d * q,
            Section::PlantA => p * p,
            Section::PlantB | Section::PlantK => p * q,
        }
    }

    /// Whether the section belongs to the optional plant block.
    pub fn is_plant(self) -> bool {
        matches!(self, Section::PlantA | Section::PlantB | Section::PlantK)
    }

    /// Whether the section is stored in a model with (or without) these optional blocks.
    pub fn present(self, lsk: bool, plant: bool) -> bool {
        (lsk || !self.is_lsk()) && (plant || !self.is_plant())
    }

    /// Whether the section belongs to the optional LSK block.
    pub fn is_lsk(self) -> bool {
        matches!(self, Section::LA | Section::LB)
    }

    /// The section's name in errors, e.g. `encoder.w1`.
    pub fn name(self) -> &'static str {
        match self {
            Section::XMean => "x_mean",
            Section::XStd => "x_std",
            Section::UScale => "u_scale",
            Section::EncW1 => "encoder.w1",
            Section::EncB1 => "encoder.b1",
            Section::EncW2 => "encoder.w2",
            Section::EncB2 => "encoder.b2",
            Section::DecW1 => "decoder.w1",
            Section::DecB1 => "decoder.b1",
            Section::DecW2 => "decoder.w2",
            Section::DecB2 => "decoder.b2",
            Section::DA => "dsk.a",
            Section::DB => "dsk.b",
            Section::LA => "lsk.a",
            Section::LB => "lsk.b",
            Section::PlantA => "plant.a",
            Section::PlantB => "plant.b",
            Section::PlantK => "plant.k",
        }
    }

    /// Position in [`Section::ALL`].
    pub(crate) fn index(self) -> usize {
        self as usize
    }
}

/// Start of every section in the parameter buffer (prefix sums in file order).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Layout {
    start: [usize; Section::ALL.len() + 1],
}

impl Layout {
    pub(crate) fn new(dims: &Dims, lsk: bool, plant: bool) -> Self {
        let mut start = [0usize; Section::ALL.len() + 1];
        for (i, s) in Section::ALL.iter().enumerate() {
            let len = if s.present(lsk, plant) { s.len(dims) } else { 0 };
            start[i + 1] = start[i] + len;
        }
        Layout { start }
    }

    pub(crate) fn range(&self, s: Section) -> core::ops::Range<usize> {
        self.start[s.index()]..self.start[s.index() + 1]
    }

    pub(crate) fn total(&self) -> usize {
        self.start[Section::ALL.len()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_ranges() {
        let d = Dims { p: 4, q: 1, d: 2, h1: 32 };
        d.validate().unwrap();
        // 4+4+1 + 128+32+64+2 + 64+32+128+4 + 4+2 = 469; LSK adds 8.
        assert_eq!(d.param_count(false, false), 469);
        assert_eq!(d.param_count(true, false), 477);
        // The plant block: A 16, B 4, K 4.
        assert_eq!(d.param_count(true, true), 501);
        assert!(Layout::new(&d, true, false).range(Section::PlantA).is_empty());
        assert_eq!(Layout::new(&d, false, true).range(Section::PlantK), 489..493);
        let l = Layout::new(&d, false, false);
        assert_eq!(l.total(), 469);
        assert_eq!(l.range(Section::EncW1), 9..137);
        assert!(l.range(Section::LA).is_empty());
        assert_eq!(
            Dims { d: 0, ..d }.validate(),
            Err(ModelError::BadDimension { field: "d", value: 0, max: MAX_D })
        );
        assert!(Dims { h1: MAX_H1 + 1, ..d }.validate().is_err());
    }
}
