//! The deployable model: normalisation, encoder Ψ, decoder Ψ⁻¹ and the latent Koopman pair,
//! held in fixed storage so that every call after loading runs without allocation.

use crate::error::{ModelError, check_len};
use crate::layout::{Dims, Layout, MAX_D, MAX_H1, MAX_P, MAX_PARAMS, MAX_Q, Section};

/// The parameters of a model as borrowed slices, one per [`Section`] (layer weights
/// input-major, Koopman matrices row-major; see [`Section`]).
#[derive(Debug, Clone, Copy)]
pub struct ModelParts<'a> {
    /// Dimensions.
    pub dims: Dims,
    /// State means (p).
    pub x_mean: &'a [f32],
    /// State standard deviations (p), > 0.
    pub x_std: &'a [f32],
    /// Input scales (q), > 0.
    pub u_scale: &'a [f32],
    /// Encoder layer 1 weights (p × h1, input-major).
    pub enc_w1: &'a [f32],
    /// Encoder layer 1 bias.
    pub enc_b1: &'a [f32],
    /// Encoder layer 2 weights (h1 × d, input-major).
    pub enc_w2: &'a [f32],
    /// Encoder layer 2 bias (d).
    pub enc_b2: &'a [f32],
    /// Decoder layer 1 weights (d × h1, input-major).
    pub dec_w1: &'a [f32],
    /// Decoder layer 1 bias (h1).
    pub dec_b1: &'a [f32],
    /// Decoder layer 2 weights (h1 × p, input-major).
    pub dec_w2: &'a [f32],
    /// Decoder layer 2 bias (p).
    pub dec_b2: &'a [f32],
    /// DSK D_A (d × d).
    pub d_a: &'a [f32],
    /// DSK D_B (d × q), acting on `u / u_scale`.
    pub d_b: &'a [f32],
    /// Optional LSK adapters (L_A, L_B), each d × d.
    pub lsk: Option<(&'a [f32], &'a [f32])>,
}

impl<'a> ModelParts<'a> {
    fn section(&self, s: Section) -> &'a [f32] {
        match s {
            Section::XMean => self.x_mean,
            Section::XStd => self.x_std,
            Section::UScale => self.u_scale,
            Section::EncW1 => self.enc_w1,
            Section::EncB1 => self.enc_b1,
            Section::EncW2 => self.enc_w2,
            Section::EncB2 => self.enc_b2,
            Section::DecW1 => self.dec_w1,
            Section::DecB1 => self.dec_b1,
            Section::DecW2 => self.dec_w2,
            Section::DecB2 => self.dec_b2,
            Section::DA => self.d_a,
            Section::DB => self.d_b,
            Section::LA => self.lsk.map_or(&[], |l| l.0),
            Section::LB => self.lsk.map_or(&[], |l| l.1),
            Section::PlantA | Section::PlantB | Section::PlantK => &[],
        }
    }
}

/// A loaded model. Construction validates everything; the step functions only check lengths.
#[derive(Clone)]
pub struct Model {
    dims: Dims,
    has_lsk: bool,
    has_plant: bool,
    layout: Layout,
    params: [f32; MAX_PARAMS],
    inv_std: [f32; MAX_P],
    /// The narrow output layers' weights one output per row ([`NARROW`] rows of up to
    /// [`MAX_H1`] for the encoder, then as many for the decoder), read in [`out_layer`].
    narrow_t: [f32; 2 * NARROW * MAX_H1],
    /// Effective K_A: L_A D_A with an LSK block, D_A otherwise (d × d).
    k_a: [f32; MAX_D * MAX_D],
    /// Effective K_B in physical input units: (L_B D_B) diag(1 / u_scale) (d × q).
    k_b: [f32; MAX_D * MAX_Q],
}

impl core::fmt::Debug for Model {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Model")
            .field("dims", &self.dims)
            .field("has_lsk", &self.has_lsk)
            .field("has_plant", &self.has_plant)
            .finish_non_exhaustive()
    }
}

impl PartialEq for Model {
    fn eq(&self, o: &Self) -> bool {
        self.dims == o.dims
            && self.has_lsk == o.has_lsk
            && self.has_plant == o.has_plant
            && self.stored() == o.stored()
    }
}

impl Model {
    /// Builds a model from its parts; errors name the section and index at fault.
    pub fn from_parts(parts: &ModelParts<'_>) -> Result<Model, ModelError> {
        let dims = parts.dims;
        dims.validate()?;
        let has_lsk = parts.lsk.is_some();
        let needed = dims.param_count(has_lsk, false);
        if needed > MAX_PARAMS {
            return Err(ModelError::Capacity { needed, max: MAX_PARAMS });
        }
        let layout = Layout::new(&dims, has_lsk, false);
        let mut params = [0f32; MAX_PARAMS];
        for s in Section::ALL {
            if !s.present(has_lsk, false) {
                continue;
            }
            let src = parts.section(s);
            check_len(s.name(), src.len(), s.len(&dims))?;
            params[layout.range(s)].copy_from_slice(src);
        }
        Self::from_params(dims, has_lsk, false, layout, params)
    }

    /// This model with the decoded controllers' plant block: the full-state model
    /// `x' = A x + B u` (A p × p, B p × q, row-major, physical units) and its LQR gain K
    /// (q × p); errors name the section and index at fault.
    pub fn with_plant(&self, a: &[f32], b: &[f32], k: &[f32]) -> Result<Model, ModelError> {
        let dims = self.dims;
        let needed = dims.param_count(self.has_lsk, true);
        if needed > MAX_PARAMS {
            return Err(ModelError::Capacity { needed, max: MAX_PARAMS });
        }
        let layout = Layout::new(&dims, self.has_lsk, true);
        let mut params = [0f32; MAX_PARAMS];
        for s in Section::ALL {
            if !s.present(self.has_lsk, true) {
                continue;
            }
            let src = match s {
                Section::PlantA => a,
                Section::PlantB => b,
                Section::PlantK => k,
                _ => self.section(s),
            };
            check_len(s.name(), src.len(), s.len(&dims))?;
            params[layout.range(s)].copy_from_slice(src);
        }
        Self::from_params(dims, self.has_lsk, true, layout, params)
    }

    /// Whether the decoded controllers' plant block is present.
    pub fn has_plant(&self) -> bool {
        self.has_plant
    }

    /// The plant block, (A p × p, B p × q, K q × p) row-major, when present.
    pub fn plant(&self) -> Option<(&[f32], &[f32], &[f32])> {
        self.has_plant.then(|| {
            (self.section(Section::PlantA), self.section(Section::PlantB), self.section(Section::PlantK))
        })
    }

    /// Validates the stored parameters and derives the effective Koopman pair.
    pub(crate) fn from_params(
        dims: Dims,
        has_lsk: bool,
        has_plant: bool,
        layout: Layout,
        params: [f32; MAX_PARAMS],
    ) -> Result<Model, ModelError> {
        for s in Section::ALL {
            let vals = &params[layout.range(s)];
            if let Some(index) = vals.iter().position(|v| !v.is_finite()) {
                return Err(ModelError::NonFinite { section: s.name(), index });
            }
            let is_scale = matches!(s, Section::XStd | Section::UScale);
            if let Some(index) = vals.iter().position(|v| is_scale && *v <= 0.0) {
                return Err(ModelError::BadScale { section: s.name(), index });
            }
        }
        let mut m = Model {
            dims,
            has_lsk,
            has_plant,
            layout,
            params,
            inv_std: [0.0; MAX_P],
            narrow_t: [0.0; 2 * NARROW * MAX_H1],
            k_a: [0.0; MAX_D * MAX_D],
            k_b: [0.0; MAX_D * MAX_Q],
        };
        m.derive();
        // The composition can overflow even when every factor is finite.
        if let Some(index) = m.k_a[..dims.d * dims.d].iter().position(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite { section: "koopman.a (composed)", index });
        }
        if let Some(index) = m.k_b[..dims.d * dims.q].iter().position(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite { section: "koopman.b (composed)", index });
        }
        Ok(m)
    }

    fn derive(&mut self) {
        let Dims { p, q, d, h1 } = self.dims;
        for i in 0..p {
            self.inv_std[i] = 1.0 / self.section(Section::XStd)[i];
        }
        for (sec, n, at) in [(Section::EncW2, d, 0), (Section::DecW2, p, NARROW * MAX_H1)] {
            if n <= NARROW {
                let mut t = [0f32; NARROW * MAX_H1];
                let w = self.section(sec);
                for i in 0..h1 {
                    for o in 0..n {
                        t[o * h1 + i] = w[i * n + o];
                    }
                }
                self.narrow_t[at..at + NARROW * MAX_H1].copy_from_slice(&t);
            }
        }
        let (da, db) = (self.section(Section::DA), self.section(Section::DB));
        let mut ka = [0f32; MAX_D * MAX_D];
        let mut kb = [0f32; MAX_D * MAX_Q];
        if self.has_lsk {
            let (la, lb) = (self.section(Section::LA), self.section(Section::LB));
            matmul(la, da, d, d, d, &mut ka);
            matmul(lb, db, d, d, q, &mut kb);
        } else {
            ka[..d * d].copy_from_slice(da);
            kb[..d * q].copy_from_slice(db);
        }
        let us = self.section(Section::UScale);
        for i in 0..d {
            for j in 0..q {
                kb[i * q + j] /= us[j];
            }
        }
        self.k_a = ka;
        self.k_b = kb;
    }

    /// Dimensions.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Whether an LSK block is present (prediction then uses L_A D_A and L_B D_B).
    pub fn has_lsk(&self) -> bool {
        self.has_lsk
    }

    /// The stored values of one section (empty for an absent optional block).
    pub fn section(&self, s: Section) -> &[f32] {
        &self.params[self.layout.range(s)]
    }

    /// Every stored value in file order.
    pub fn stored(&self) -> &[f32] {
        &self.params[..self.layout.total()]
    }

    /// The effective latent state matrix K_A (d × d, row-major).
    pub fn koopman_a(&self) -> &[f32] {
        &self.k_a[..self.dims.d * self.dims.d]
    }

    /// The effective latent input matrix K_B in physical input units (d × q, row-major).
    pub fn koopman_b(&self) -> &[f32] {
        &self.k_b[..self.dims.d * self.dims.q]
    }

    /// Ψ: state `x` (p) to latent `z` (d).
    pub fn encode(&self, x: &[f32], z: &mut [f32]) -> Result<(), ModelError> {
        let Dims { p, d, h1, .. } = self.dims;
        check_len("x", x.len(), p)?;
        check_len("z", z.len(), d)?;
        check_finite("x", x)?;
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the core has AVX2 (checked on the line above).
            unsafe { self.encode_avx2(x, z, p, h1) };
            return Ok(());
        }
        self.encode_any::<false>(x, z, p, h1);
        Ok(())
    }

    /// [`Model::encode`] after the checks; the common hidden width gets a buffer of its own
    /// size (no 128-float scratch to clear), and the common state width (4) a normalised input
    /// of its own size.
    #[inline(always)]
    fn encode_any<const WIDE: bool>(&self, x: &[f32], z: &mut [f32], p: usize, h1: usize) {
        match (h1, p) {
            (32, 4) => self.encode_in::<32, 4, WIDE>(x, z, p, h1),
            (32, _) => self.encode_in::<32, MAX_P, WIDE>(x, z, p, h1),
            _ => self.encode_in::<MAX_H1, MAX_P, WIDE>(x, z, p, h1),
        }
    }

    /// [`Model::encode_any`] compiled for AVX2: the same operations in the same order, so the
    /// same bits, in wider lanes.
    ///
    /// # Safety
    /// The core must have AVX2.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    unsafe fn encode_avx2(&self, x: &[f32], z: &mut [f32], p: usize, h1: usize) {
        self.encode_any::<true>(x, z, p, h1);
    }

    /// [`Model::encode`] after the checks, with a hidden buffer of `H ≥ h1` floats.
    #[inline(always)]
    fn encode_in<const H: usize, const P: usize, const WIDE: bool>(
        &self,
        x: &[f32],
        z: &mut [f32],
        p: usize,
        h1: usize,
    ) {
        let (mean, w1, b1, w2, b2) = (
            self.section(Section::XMean),
            self.section(Section::EncW1),
            self.section(Section::EncB1),
            self.section(Section::EncW2),
            self.section(Section::EncB2),
        );
        let mut xn = [0f32; P];
        for (o, ((&xi, &m), &s)) in xn[..p].iter_mut().zip(x.iter().zip(mean).zip(&self.inv_std)) {
            *o = (xi - m) * s;
        }
        let mut h = [0f32; H];
        dense(w1, b1, &xn[..p], &mut h[..h1], relu);
        out_layer::<WIDE>(w2, &self.narrow_t[..NARROW * MAX_H1], b2, &h[..h1], z, |_, v| sigmoid(v));
    }

    /// Ψ⁻¹: latent `z` (d) to state `x` (p) in physical units.
    pub fn decode(&self, z: &[f32], x: &mut [f32]) -> Result<(), ModelError> {
        let Dims { p, d, h1, .. } = self.dims;
        check_len("z", z.len(), d)?;
        check_len("x", x.len(), p)?;
        check_finite("z", z)?;
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the core has AVX2 (checked on the line above).
            unsafe { self.decode_avx2(z, x, h1) };
            return Ok(());
        }
        self.decode_any::<false>(z, x, h1);
        Ok(())
    }

    /// [`Model::decode`] after the checks; the common sizes get slices of constant length, so
    /// their loops are unrolled.
    #[inline(always)]
    fn decode_any<const WIDE: bool>(&self, z: &[f32], x: &mut [f32], h1: usize) {
        match (h1, z.len(), x.len()) {
            (32, 2, 4) => self.decode_in::<32, WIDE>(&z[..2], &mut x[..4], 32),
            (32, 4, 4) => self.decode_in::<32, WIDE>(&z[..4], &mut x[..4], 32),
            (32, _, _) => self.decode_in::<32, WIDE>(z, x, h1),
            _ => self.decode_in::<MAX_H1, WIDE>(z, x, h1),
        }
    }

    /// [`Model::decode_any`] compiled for AVX2 (the same bits).
    ///
    /// # Safety
    /// The core must have AVX2.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    unsafe fn decode_avx2(&self, z: &[f32], x: &mut [f32], h1: usize) {
        self.decode_any::<true>(z, x, h1);
    }

    /// [`Model::decode`] after the checks, with a hidden buffer of `H ≥ h1` floats.
    #[inline(always)]
    fn decode_in<const H: usize, const WIDE: bool>(&self, z: &[f32], x: &mut [f32], h1: usize) {
        let mut h = [0f32; H];
        dense(self.section(Section::DecW1), self.section(Section::DecB1), z, &mut h[..h1], relu);
        // Back to physical units in the store: the output read back whole after its scalar
        // stores waited for them to retire (no store forwarding), 3 % of the call.
        let (mean, std) = (self.section(Section::XMean), self.section(Section::XStd));
        let (w2, b2) = (self.section(Section::DecW2), self.section(Section::DecB2));
        out_layer::<WIDE>(w2, &self.narrow_t[NARROW * MAX_H1..], b2, &h[..h1], x, |o, v| {
            v * std[o] + mean[o]
        });
    }

    /// One latent step `z_next = K_A z + K_B u` (u in physical units).
    pub fn predict(&self, z: &[f32], u: &[f32], z_next: &mut [f32]) -> Result<(), ModelError> {
        let Dims { q, d, .. } = self.dims;
        check_len("z", z.len(), d)?;
        check_len("u", u.len(), q)?;
        check_len("z_next", z_next.len(), d)?;
        check_finite("z", z)?;
        check_finite("u", u)?;
        self.step_unchecked(z, u, z_next);
        Ok(())
    }

    /// [`Model::predict`] for many rows at once: row r of `z` (rows × d) and of `u` (rows × q),
    /// in float64 as callers hold them, gives row r of `out` (rows × d); the model computes in
    /// float32 as [`Model::predict`] does, with the same bits. Lengths and finiteness are checked
    /// once for the whole batch (the error's index is the flat index).
    pub fn predict_rows(&self, z: &[f64], u: &[f64], out: &mut [f64]) -> Result<(), ModelError> {
        let Dims { q, d, .. } = self.dims;
        let rows = z.len() / d;
        check_len("z", z.len(), rows * d)?;
        check_len("u", u.len(), rows * q)?;
        check_len("out", out.len(), rows * d)?;
        for (what, v) in [("z", z), ("u", u)] {
            if let Some(index) = v.iter().position(|x| !(*x as f32).is_finite()) {
                return Err(ModelError::NonFiniteInput { what, index });
            }
        }
        match (d, q) {
            (1, 1) => self.rows_fixed::<1, 1>(z, u, out),
            (2, 1) => self.rows_fixed::<2, 1>(z, u, out),
            (3, 1) => self.rows_fixed::<3, 1>(z, u, out),
            (4, 1) => self.rows_fixed::<4, 1>(z, u, out),
            _ => {
                let (mut zi, mut ui, mut o) = ([0f32; MAX_D], [0f32; crate::layout::MAX_Q], [0f32; MAX_D]);
                for ((zr, ur), or) in z.chunks_exact(d).zip(u.chunks_exact(q)).zip(out.chunks_exact_mut(d)) {
                    zi[..d].iter_mut().zip(zr).for_each(|(a, &b)| *a = b as f32);
                    ui[..q].iter_mut().zip(ur).for_each(|(a, &b)| *a = b as f32);
                    self.step_unchecked(&zi[..d], &ui[..q], &mut o[..d]);
                    or.iter_mut().zip(&o[..d]).for_each(|(a, &b)| *a = f64::from(b));
                }
            }
        }
        Ok(())
    }

    /// [`Model::predict_rows`] for fixed (d, q): the pair held in locals and every row's
    /// arithmetic written out, the same operations in the same order as
    /// [`Model::step_fixed`], so the compiler can run several rows at once.
    fn rows_fixed<const D: usize, const Q: usize>(&self, z: &[f64], u: &[f64], out: &mut [f64]) {
        let mut ka = [[0f32; D]; D];
        let mut kb = [[0f32; Q]; D];
        for i in 0..D {
            for j in 0..D {
                ka[i][j] = self.k_a[i * D + j];
            }
            for j in 0..Q {
                kb[i][j] = self.k_b[i * Q + j];
            }
        }
        for ((zr, ur), or) in z.chunks_exact(D).zip(u.chunks_exact(Q)).zip(out.chunks_exact_mut(D)) {
            for i in 0..D {
                let mut acc = 0f32;
                for j in 0..D {
                    acc += ka[i][j] * zr[j] as f32;
                }
                for j in 0..Q {
                    acc += kb[i][j] * ur[j] as f32;
                }
                or[i] = f64::from(acc);
            }
        }
    }

    /// The rollout `z̃_{t+1} = K_A z̃_t + K_B u_t` from `z0` for `us.len() / q` steps into `out`
    /// (steps × d, row-major).
    pub fn predict_n(&self, z0: &[f32], us: &[f32], out: &mut [f32]) -> Result<(), ModelError> {
        let Dims { q, d, .. } = self.dims;
        check_len("z0", z0.len(), d)?;
        if !us.len().is_multiple_of(q) {
            return Err(ModelError::Length { what: "us", expected: us.len() / q * q, got: us.len() });
        }
        let steps = us.len() / q;
        check_len("out", out.len(), steps * d)?;
        check_finite("z0", z0)?;
        check_finite("us", us)?;
        match (d, q) {
            (1, 1) => self.rollout_fixed::<1, 1>(z0, us, out),
            (2, 1) => self.rollout_fixed::<2, 1>(z0, us, out),
            (3, 1) => self.rollout_fixed::<3, 1>(z0, us, out),
            (4, 1) => self.rollout_fixed::<4, 1>(z0, us, out),
            _ => {
                let mut z = [0f32; MAX_D];
                z[..d].copy_from_slice(z0);
                for (u, next) in us.chunks_exact(q).zip(out.chunks_exact_mut(d)) {
                    self.step_unchecked(&z[..d], u, next);
                    z[..d].copy_from_slice(next);
                }
            }
        }
        Ok(())
    }

    /// [`Model::predict_n`]'s steps for a latent and input width known at compile time: the
    /// latent held in a fixed-size array between steps, each step `step_fixed`.
    #[inline]
    fn rollout_fixed<const D: usize, const Q: usize>(&self, z0: &[f32], us: &[f32], out: &mut [f32]) {
        let mut z: [f32; D] = z0.try_into().expect("length checked by the caller");
        for (u, next) in us.chunks_exact(Q).zip(out.chunks_exact_mut(D)) {
            let mut zn = [0f32; D];
            self.step_fixed::<D, Q>(&z, u, &mut zn);
            next.copy_from_slice(&zn);
            z = zn;
        }
    }

    #[inline(always)]
    fn step_unchecked(&self, z: &[f32], u: &[f32], z_next: &mut [f32]) {
        match (self.dims.d, self.dims.q) {
            (1, 1) => self.step_fixed::<1, 1>(z, u, z_next),
            (2, 1) => self.step_fixed::<2, 1>(z, u, z_next),
            (3, 1) => self.step_fixed::<3, 1>(z, u, z_next),
            (4, 1) => self.step_fixed::<4, 1>(z, u, z_next),
            (d, q) => {
                for i in 0..d {
                    let mut acc = 0f32;
                    for j in 0..d {
                        acc += self.k_a[i * d + j] * z[j];
                    }
                    for j in 0..q {
                        acc += self.k_b[i * q + j] * u[j];
                    }
                    z_next[i] = acc;
                }
            }
        }
    }

    /// `step_unchecked` for a latent and input width known at compile time (same order of
    /// additions).
    #[inline(always)]
    fn step_fixed<const D: usize, const Q: usize>(&self, z: &[f32], u: &[f32], z_next: &mut [f32]) {
        let z: &[f32; D] = z.try_into().expect("length checked by the caller");
        let u: &[f32; Q] = u.try_into().expect("length checked by the caller");
        let z_next: &mut [f32; D] = z_next.try_into().expect("length checked by the caller");
        for i in 0..D {
            let mut acc = 0f32;
            for j in 0..D {
                acc += self.k_a[i * D + j] * z[j];
            }
            for j in 0..Q {
                acc += self.k_b[i * Q + j] * u[j];
            }
            z_next[i] = acc;
        }
    }

    /// Jacobian ∂Ψ⁻¹/∂z at `z` in physical units, into `jac` (p × d, row-major). At a ReLU kink
    /// the derivative taken is 0 (the unit counts as inactive).
    pub fn decoder_jacobian(&self, z: &[f32], jac: &mut [f32]) -> Result<(), ModelError> {
        let Dims { p, d, h1, .. } = self.dims;
        check_len("z", z.len(), d)?;
        check_len("jac", jac.len(), p * d)?;
        check_finite("z", z)?;
        let (w1, b1, w2, std) = (
            self.section(Section::DecW1),
            self.section(Section::DecB1),
            self.section(Section::DecW2),
            self.section(Section::XStd),
        );
        let mut pre = [0f32; MAX_H1];
        dense(w1, b1, z, &mut pre[..h1], |_, v| v);
        for i in 0..p {
            for j in 0..d {
                let mut acc = 0f32;
                for k in 0..h1 {
                    if pre[k] > 0.0 {
                        acc += w2[k * p + i] * w1[j * h1 + k];
                    }
                }
                jac[i * d + j] = std[i] * acc;
            }
        }
        Ok(())
    }
}

/// `y = b + Σ_i x_i W[i, :]` for input-major `W` (x.len() × y.len()), one contiguous
/// multiply-add per input. Common widths get a fixed-size accumulator (unrolled, vectorised).
/// Every path is a fixed order of additions, so a model's outputs are the same bits on every
/// target. `then(o, v)` is applied to output `o` before it is stored (the layer's activation,
/// or a rescaling).
#[inline(always)]
fn dense(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32], then: impl Fn(usize, f32) -> f32 + Copy) {
    match y.len() {
        1 => dense_fixed::<1>(w, b, x, y, then),
        2 => dense_fixed::<2>(w, b, x, y, then),
        3 => dense_fixed::<3>(w, b, x, y, then),
        4 => dense_fixed::<4>(w, b, x, y, then),
        8 => dense_fixed::<8>(w, b, x, y, then),
        16 => dense_fixed::<16>(w, b, x, y, then),
        32 => dense_fixed::<32>(w, b, x, y, then),
        64 => dense_fixed::<64>(w, b, x, y, then),
        n => {
            y.copy_from_slice(b);
            for (col, &xi) in w.chunks_exact(n).zip(x) {
                for (yo, wo) in y.iter_mut().zip(col) {
                    *yo += wo * xi;
                }
            }
            for (o, yo) in y.iter_mut().enumerate() {
                *yo = then(o, *yo);
            }
        }
    }
}

/// [`dense`] for N outputs with their sums in registers.
#[inline(always)]
fn dense_fixed<const N: usize>(
    w: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    then: impl Fn(usize, f32) -> f32,
) {
    let mut acc = [0f32; N];
    acc.copy_from_slice(b);
    for (col, &xi) in w.chunks_exact(N).zip(x) {
        for o in 0..N {
            acc[o] += col[o] * xi;
        }
    }
    for o in 0..N {
        y[o] = then(o, acc[o]);
    }
}

/// Outputs up to which an output layer is narrow (its weights are also held one output per row).
const NARROW: usize = 4;

/// Lanes of a narrow layer's sums.
const LANES: usize = 8;

/// An output layer: [`dense`] on the input-major `w`, or for a narrow one (≤ [`NARROW`] outputs
/// over ≥ 2 · [`LANES`] inputs) one [`lane_dot`] per output on `wt`, its weights one output per
/// row. `WIDE` is set only in the AVX2 builds, which then sum eight lanes at once in the same
/// order (so the same bits).
#[inline(always)]
fn out_layer<const WIDE: bool>(
    w: &[f32],
    wt: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    then: impl Fn(usize, f32) -> f32 + Copy,
) {
    let n = x.len();
    if y.len() > NARROW || n < 2 * LANES {
        dense(w, b, x, y, then);
        return;
    }
    for (o, (yo, row)) in y.iter_mut().zip(wt.chunks_exact(n)).enumerate() {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if WIDE && n.is_multiple_of(LANES) {
            // SAFETY: `WIDE` is set only under `encode_avx2` and `decode_avx2`, whose callers
            // checked that the core has AVX2.
            *yo = then(o, b[o] + unsafe { lane_dot_avx2(row, x) });
            continue;
        }
        *yo = then(o, b[o] + lane_dot(row, x));
    }
}

/// `Σ_i w_i x_i` for n ≥ 2 · [`LANES`] in a fixed order: input i goes to lane i mod 8 of
/// accumulator (i div 8) mod 2, the first two chunks start the accumulators, later ones add to
/// them in order; then the two accumulators are added lane by lane to a_0…a_7, and
/// ((a_0 + a_4) + (a_2 + a_6)) + ((a_1 + a_5) + (a_3 + a_7)) is the sum. The dependency chain
/// is a multiply and n / 16 + 3 additions (five for 32 inputs).
#[inline(always)]
fn lane_dot(w: &[f32], x: &[f32]) -> f32 {
    let mut even: [f32; LANES] = core::array::from_fn(|l| w[l] * x[l]);
    let mut odd: [f32; LANES] = core::array::from_fn(|l| w[LANES + l] * x[LANES + l]);
    for (c, (ws, xs)) in w[2 * LANES..].chunks(LANES).zip(x[2 * LANES..].chunks(LANES)).enumerate() {
        let acc = if c % 2 == 0 { &mut even } else { &mut odd };
        for ((a, wi), xi) in acc.iter_mut().zip(ws).zip(xs) {
            *a += wi * xi;
        }
    }
    let a: [f32; LANES] = core::array::from_fn(|l| even[l] + odd[l]);
    let t: [f32; 4] = core::array::from_fn(|l| a[l] + a[l + 4]);
    (t[0] + t[2]) + (t[1] + t[3])
}

/// [`lane_dot`] for n a multiple of [`LANES`], eight lanes at once: the same operations in the
/// same order, so the same bits.
///
/// # Safety
/// The core must have AVX2.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn lane_dot_avx2(w: &[f32], x: &[f32]) -> f32 {
    use core::arch::x86_64::{
        _mm_add_ps, _mm_add_ss, _mm_cvtss_f32, _mm_movehdup_ps, _mm_movehl_ps, _mm256_add_ps,
        _mm256_castps256_ps128, _mm256_extractf128_ps, _mm256_loadu_ps, _mm256_mul_ps,
    };
    let n = x.len();
    assert!(n >= 2 * LANES && n.is_multiple_of(LANES) && w.len() == n, "lane_dot_avx2: {} and {n}", w.len());
    let (wp, xp) = (w.as_ptr(), x.as_ptr());
    // SAFETY: every load reads eight floats at an offset c ≤ n − 8 of slices of length n.
    unsafe {
        let prod = |c: usize| _mm256_mul_ps(_mm256_loadu_ps(wp.add(c)), _mm256_loadu_ps(xp.add(c)));
        let (mut even, mut odd) = (prod(0), prod(LANES));
        let mut c = 2 * LANES;
        while c < n {
            even = _mm256_add_ps(even, prod(c));
            if c + LANES < n {
                odd = _mm256_add_ps(odd, prod(c + LANES));
            }
            c += 2 * LANES;
        }
        let a = _mm256_add_ps(even, odd);
        let t = _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps::<1>(a));
        let u = _mm_add_ps(t, _mm_movehl_ps(t, t));
        _mm_cvtss_f32(_mm_add_ss(u, _mm_movehdup_ps(u)))
    }
}

/// The ReLU as a [`dense`] store step.
#[inline(always)]
fn relu(_: usize, v: f32) -> f32 {
    v.max(0.0)
}

/// Logistic sigmoid of the input clamped to [−30, 30] (so no subnormal ever appears; in f32
/// the value is exactly 1 from 17 on), with an exponential of our own in f32 only
/// ([`crate::exp`]), so the bits are the same on every target. The trainer's sigmoid clamps
/// the same way.
#[inline]
fn sigmoid(v: f32) -> f32 {
    1.0 / crate::exp::one_plus_exp(-v.clamp(-30.0, 30.0))
}

/// `c = a b` for row-major a (n × k), b (k × m).
fn matmul(a: &[f32], b: &[f32], n: usize, k: usize, m: usize, c: &mut [f32]) {
    for i in 0..n {
        for j in 0..m {
            let mut acc = 0f32;
            for l in 0..k {
                acc += a[i * k + l] * b[l * m + j];
            }
            c[i * m + j] = acc;
        }
    }
}

#[inline]
fn check_finite(what: &'static str, v: &[f32]) -> Result<(), ModelError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(ModelError::NonFiniteInput { what, index }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::random_model;

    /// An independent f64 forward pass over the stored sections.
    fn encode_f64(m: &Model, x: &[f64]) -> [f64; 16] {
        let Dims { p, d, h1, .. } = m.dims();
        let s = |sec| m.section(sec).iter().map(|&v| f64::from(v)).collect::<std::vec::Vec<_>>();
        let (mean, std, w1, b1, w2, b2) = (
            s(Section::XMean),
            s(Section::XStd),
            s(Section::EncW1),
            s(Section::EncB1),
            s(Section::EncW2),
            s(Section::EncB2),
        );
        let xn: std::vec::Vec<f64> = (0..p).map(|i| (x[i] - mean[i]) / std[i]).collect();
        let h: std::vec::Vec<f64> =
            (0..h1).map(|k| (b1[k] + (0..p).map(|i| w1[i * h1 + k] * xn[i]).sum::<f64>()).max(0.0)).collect();
        let mut z = [0f64; 16];
        for j in 0..d {
            let a = b2[j] + (0..h1).map(|k| w2[k * d + j] * h[k]).sum::<f64>();
            z[j] = 1.0 / (1.0 + (-a).exp());
        }
        z
    }

    #[test]
    fn encode_matches_an_independent_f64_pass() {
        let m = random_model(Dims { p: 4, q: 1, d: 4, h1: 32 }, false, 11);
        let x = [0.3f32, -0.2, 0.05, 0.4];
        let mut z = [0f32; 4];
        m.encode(&x, &mut z).unwrap();
        let r = encode_f64(&m, &x.map(f64::from));
        for j in 0..4 {
            assert!((f64::from(z[j]) - r[j]).abs() < 1e-6, "z[{j}] {} vs {}", z[j], r[j]);
        }
    }

    #[test]
    fn predict_rows_equals_predict_row_by_row_and_checks_the_batch() {
        for (d, q) in [(2, 1), (4, 1), (4, 2), (7, 1)] {
            let m = random_model(Dims { p: 4, q, d, h1: 8 }, true, 5);
            let rows = 9;
            let z: Vec<f64> = (0..rows * d).map(|i| (i as f64 * 0.37).sin()).collect();
            let u: Vec<f64> = (0..rows * q).map(|i| (i as f64 * 0.91).cos()).collect();
            let mut out = vec![0.0; rows * d];
            m.predict_rows(&z, &u, &mut out).unwrap();
            for r in 0..rows {
                let zi: Vec<f32> = z[r * d..(r + 1) * d].iter().map(|&v| v as f32).collect();
                let ui: Vec<f32> = u[r * q..(r + 1) * q].iter().map(|&v| v as f32).collect();
                let mut o = vec![0f32; d];
                m.predict(&zi, &ui, &mut o).unwrap();
                let want: Vec<f64> = o.iter().map(|&v| f64::from(v)).collect();
                assert_eq!(&out[r * d..(r + 1) * d], &want[..], "d = {d}, row {r}");
            }
            let mut bad = z.clone();
            bad[d + 1] = f64::NAN;
            assert!(
                matches!(m.predict_rows(&bad, &u, &mut out), Err(ModelError::NonFiniteInput { what: "z", index }) if index == d + 1)
            );
            assert!(m.predict_rows(&z[..d * rows - 1], &u, &mut out).is_err(), "a partial row");
            assert!(m.predict_rows(&z, &u[..q * (rows - 1)], &mut out).is_err(), "too few inputs");
        }
    }

    #[test]
    fn lsk_composes_and_rollout_equals_repeated_steps() {
        let m = random_model(Dims { p: 4, q: 1, d: 2, h1: 16 }, true, 4);
        let (la, da) = (m.section(Section::LA), m.section(Section::DA));
        let expect = la[0] * da[0] + la[1] * da[2];
        assert_eq!(m.koopman_a()[0], expect);
        let us = [1.0f32, -2.0, 0.5];
        let mut out = [0f32; 6];
        m.predict_n(&[0.4, 0.6], &us, &mut out).unwrap();
        let mut z = [0.4f32, 0.6];
        for t in 0..3 {
            let mut n = [0f32; 2];
            m.predict(&z, &us[t..t + 1], &mut n).unwrap();
            assert_eq!(&out[2 * t..2 * t + 2], &n);
            z = n;
        }
    }

    /// `predict_n` against one `predict` a step, bit for bit, on the widths with a fixed-size
    /// path (1–4 latents, one input) and on ones without (5 or 16 latents; two inputs).
    #[test]
    fn a_rollout_equals_repeated_steps_on_every_path() {
        for (d, q) in [(1, 1), (2, 1), (3, 1), (4, 1), (5, 1), (16, 1), (3, 2)] {
            let m = random_model(Dims { p: 4, q, d, h1: 8 }, d % 2 == 0, 11 + d as u64);
            let steps = 37;
            let us: Vec<f32> = (0..steps * q).map(|i| libm::sinf(i as f32 * 0.7) * 3.0).collect();
            let z0: Vec<f32> = (0..d).map(|i| 0.5 - 0.07 * i as f32).collect();
            let mut out = vec![0f32; steps * d];
            m.predict_n(&z0, &us, &mut out).unwrap();
            let mut z = z0.clone();
            for t in 0..steps {
                let mut n = vec![0f32; d];
                m.predict(&z, &us[t * q..(t + 1) * q], &mut n).unwrap();
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&out[t * d..(t + 1) * d]), bits(&n), "d = {d}, q = {q}, step {t}");
                z = n;
            }
        }
    }

    #[test]
    fn decoder_jacobian_matches_central_differences() {
        let m = random_model(Dims { p: 4, q: 1, d: 2, h1: 32 }, false, 9);
        let z = [0.37f32, 0.61];
        let mut jac = [0f32; 8];
        m.decoder_jacobian(&z, &mut jac).unwrap();
        let h = 1e-3f32;
        for j in 0..2 {
            let (mut zp, mut zm) = (z, z);
            zp[j] += h;
            zm[j] -= h;
            let (mut xp, mut xm) = ([0f32; 4], [0f32; 4]);
            m.decode(&zp, &mut xp).unwrap();
            m.decode(&zm, &mut xm).unwrap();
            for i in 0..4 {
                let fd = (xp[i] - xm[i]) / (2.0 * h);
                assert!(
                    (fd - jac[i * 2 + j]).abs() < 2e-3 * (1.0 + fd.abs()),
                    "J[{i},{j}] {fd} vs {}",
                    jac[i * 2 + j]
                );
            }
        }
    }

    /// The AVX2 builds of encode and decode give the plain build's bits, on every width the
    /// dispatch tells apart (h1 = 32 and the others, narrow and fixed outputs).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[test]
    fn the_avx2_encode_and_decode_equal_the_plain_ones_bit_for_bit() {
        if !std::is_x86_feature_detected!("avx2") {
            std::eprintln!("no AVX2 on this core: the AVX2 builds are not used here");
            return;
        }
        let mut rng = crate::testing::SplitMix::new(3);
        for (d, h1) in [
            (1usize, 32usize),
            (2, 32),
            (3, 32),
            (4, 32),
            (2, 16),
            (2, 24),
            (4, 40),
            (4, 7),
            (4, 20),
            (8, 64),
        ] {
            let m = random_model(Dims { p: 4, q: 1, d, h1 }, false, 7 + d as u64);
            for _ in 0..500 {
                // Magnitudes from 1e-3 to 1e3, so a changed order of additions would show.
                let x: [f32; 4] =
                    core::array::from_fn(|_| rng.uniform(1.0) * 10f32.powi((rng.next_u64() % 7) as i32 - 3));
                let (mut z1, mut z2) = ([0f32; 8], [0f32; 8]);
                m.encode_any::<false>(&x, &mut z1[..d], 4, h1);
                // SAFETY: the core has AVX2 (checked above).
                unsafe { m.encode_avx2(&x, &mut z2[..d], 4, h1) };
                assert_eq!(z1.map(f32::to_bits), z2.map(f32::to_bits), "encode, d = {d}, h1 = {h1}");
                let (mut x1, mut x2) = ([0f32; 4], [0f32; 4]);
                m.decode_any::<false>(&z1[..d], &mut x1, h1);
                // SAFETY: as above.
                unsafe { m.decode_avx2(&z1[..d], &mut x2, h1) };
                assert_eq!(x1.map(f32::to_bits), x2.map(f32::to_bits), "decode, d = {d}, h1 = {h1}");
            }
        }
    }

    #[test]
    fn narrow_layers_sum_in_lane_order_to_the_plain_sum() {
        for n in [1usize, 2, 3, 4] {
            for k in [16usize, 17, 23, 24, 32, 37, 40, 64] {
                let w: std::vec::Vec<f32> = (0..k * n).map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.11).collect();
                let b: std::vec::Vec<f32> = (0..n).map(|i| 0.3 - i as f32 * 0.2).collect();
                let x: std::vec::Vec<f32> = (0..k).map(|i| ((i * 5 % 11) as f32 - 5.0) * 0.07).collect();
                let mut wt = std::vec![0f32; k * n];
                for i in 0..k {
                    for o in 0..n {
                        wt[o * k + i] = w[i * n + o];
                    }
                }
                let mut y = [0f32; 4];
                out_layer::<false>(&w, &wt, &b, &x, &mut y[..n], |_, v| v);
                for o in 0..n {
                    let want: f64 = f64::from(b[o])
                        + (0..k).map(|i| f64::from(w[i * n + o]) * f64::from(x[i])).sum::<f64>();
                    assert!(
                        (f64::from(y[o]) - want).abs() < 1e-5,
                        "n = {n}, k = {k}, o = {o}: {} vs {want}",
                        y[o]
                    );
                    // The documented order, bit for bit: input i to lane i mod 8 of accumulator
                    // (i div 8) mod 2, started by the first product, then the fixed tree.
                    let mut acc = [[None::<f32>; 8]; 2];
                    for i in 0..k {
                        let slot = &mut acc[(i / 8) % 2][i % 8];
                        let p = w[i * n + o] * x[i];
                        *slot = Some(slot.map_or(p, |s| s + p));
                    }
                    let a: [f32; 8] = core::array::from_fn(|l| acc[0][l].unwrap() + acc[1][l].unwrap());
                    let sum = ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]));
                    assert_eq!(
                        y[o].to_bits(),
                        (b[o] + sum).to_bits(),
                        "n = {n}, k = {k}, o = {o}: the order"
                    );
                }
            }
        }
    }

    #[test]
    fn bad_calls_are_errors() {
        let m = random_model(Dims { p: 4, q: 1, d: 2, h1: 8 }, false, 1);
        let mut z = [0f32; 2];
        assert_eq!(m.encode(&[0.0; 3], &mut z), Err(ModelError::Length { what: "x", expected: 4, got: 3 }));
        assert_eq!(
            m.encode(&[0.0, f32::NAN, 0.0, 0.0], &mut z),
            Err(ModelError::NonFiniteInput { what: "x", index: 1 })
        );
        let mut x = [0f32; 4];
        assert!(m.decode(&[0.0; 3], &mut x).is_err());
        assert!(m.predict(&[0.0; 2], &[f32::INFINITY], &mut z).is_err());
        let mut out = [0f32; 3];
        assert!(m.predict_n(&[0.0; 2], &[0.0; 2], &mut out).is_err());
        let parts = ModelParts {
            dims: Dims { p: 4, q: 1, d: 2, h1: 8 },
            x_mean: &[0.0; 4],
            x_std: &[1.0; 4],
            u_scale: &[1.0],
            enc_w1: &[0.0; 31],
            enc_b1: &[0.0; 8],
            enc_w2: &[0.0; 16],
            enc_b2: &[0.0; 2],
            dec_w1: &[0.0; 16],
            dec_b1: &[0.0; 8],
            dec_w2: &[0.0; 32],
            dec_b2: &[0.0; 4],
            d_a: &[0.0; 4],
            d_b: &[0.0; 2],
            lsk: None,
        };
        assert_eq!(
            Model::from_parts(&parts),
            Err(ModelError::Length { what: "encoder.w1", expected: 32, got: 31 })
        );
    }
}
