//! The encoder Ψ, decoder Ψ⁻¹ and latent Koopman pair of docs/method.md on the tape, their phase-1
//! losses, and the export to a deployable `slk_core::Model`.
//!
//! Layer weights are stored input-major (in × out), so a batch (rows = samples) multiplies as
//! `x · W`, and slk-core takes them unchanged. The Koopman pair is stored transposed for the
//! same reason: `P_A = D_Aᵀ` (d × d), `P_B = D_Bᵀ` (q × d), so `z' = z · P_A + u · P_B`.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{ParamId, ParamStore, uniform_fan_in};
use slk_autodiff::Real;
use slk_autodiff::{Act, Tape, Var};

/// Network dimensions (docs/method.md: p = 4, q = 1, h1 = 32, d ∈ {2, 4}).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetDims {
    /// State dimension.
    pub p: usize,
    /// Input dimension.
    pub q: usize,
    /// Latent dimension.
    pub d: usize,
    /// Hidden width.
    pub h1: usize,
}

/// Where each block of the network lives in its [`ParamStore`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetIds {
    /// Encoder layer 1 weights (p × h1) and bias.
    pub enc_w1: ParamId,
    /// Encoder layer 1 bias (1 × h1).
    pub enc_b1: ParamId,
    /// Encoder layer 2 weights (h1 × d).
    pub enc_w2: ParamId,
    /// Encoder layer 2 bias (1 × d).
    pub enc_b2: ParamId,
    /// Decoder layer 1 weights (d × h1).
    pub dec_w1: ParamId,
    /// Decoder layer 1 bias (1 × h1).
    pub dec_b1: ParamId,
    /// Decoder layer 2 weights (h1 × p).
    pub dec_w2: ParamId,
    /// Decoder layer 2 bias (1 × p).
    pub dec_b2: ParamId,
    /// P_A = D_Aᵀ (d × d).
    pub a: ParamId,
    /// P_B = D_Bᵀ (q × d).
    pub b: ParamId,
}

/// The network's parameters as leaves of one tape.
#[derive(Debug, Clone, Copy)]
pub struct NetVars {
    enc: [Var; 4],
    dec: [Var; 4],
    /// P_A leaf.
    pub a: Var,
    /// P_B leaf.
    pub b: Var,
    /// LSK adapters Q_A = L_Aᵀ and Q_B = L_Bᵀ (d × d), when present.
    pub lsk: Option<(Var, Var)>,
    /// The goal-oriented loss's gain K_n in normalised units, when L5 is on: p × 1 (one gain
    /// for every sample) or B × p (row r the gain of sample r's own system).
    pub goal: Option<Var>,
}

impl NetVars {
    /// The encoder's second-layer weight leaf.
    pub fn enc_w2(&self) -> Var {
        self.enc[2]
    }
}

/// Where an LSK block's adapters live: Q_A = L_Aᵀ, Q_B = L_Bᵀ (d × d each), so
/// `z' = z · P_A · Q_A + u · P_B · Q_B` is `L_A D_A z + L_B D_B u` in row form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LskIds {
    /// Q_A.
    pub qa: ParamId,
    /// Q_B.
    pub qb: ParamId,
}

impl LskIds {
    /// Adds identity adapters (docs/method.md: L_A, L_B start at the identity).
    pub fn add_identity(store: &mut ParamStore, d: usize) -> LskIds {
        let eye: Vec<f32> = (0..d * d).map(|i| if i / d == i % d { 1.0 } else { 0.0 }).collect();
        LskIds { qa: store.add("lsk.a", d, d, eye.clone(), true), qb: store.add("lsk.b", d, d, eye, true) }
    }
}

impl NetIds {
    /// A seeded network: PyTorch-default uniform layers, D_A = I + U(−0.01, 0.01),
    /// D_B ~ U(−0.1, 0.1).
    pub fn init(dims: NetDims, rng: &mut ChaCha8Rng) -> (ParamStore, NetIds) {
        let NetDims { p, q, d, h1 } = dims;
        let mut s = ParamStore::default();
        let enc_w1 = s.add("encoder.w1", p, h1, uniform_fan_in(rng, p * h1, p), true);
        let enc_b1 = s.add("encoder.b1", 1, h1, uniform_fan_in(rng, h1, p), false);
        let enc_w2 = s.add("encoder.w2", h1, d, uniform_fan_in(rng, h1 * d, h1), true);
        let enc_b2 = s.add("encoder.b2", 1, d, uniform_fan_in(rng, d, h1), false);
        let dec_w1 = s.add("decoder.w1", d, h1, uniform_fan_in(rng, d * h1, d), true);
        let dec_b1 = s.add("decoder.b1", 1, h1, uniform_fan_in(rng, h1, d), false);
        let dec_w2 = s.add("decoder.w2", h1, p, uniform_fan_in(rng, h1 * p, h1), true);
        let dec_b2 = s.add("decoder.b2", 1, p, uniform_fan_in(rng, p, h1), false);
        let mut a = uniform_fan_in(rng, d * d, 10_000);
        for i in 0..d {
            a[i * d + i] += 1.0;
        }
        let a = s.add("dsk.a", d, d, a, true);
        let b = s.add("dsk.b", q, d, uniform_fan_in(rng, q * d, 100), true);
        (s, NetIds { enc_w1, enc_b1, enc_w2, enc_b2, dec_w1, dec_b1, dec_w2, dec_b2, a, b })
    }

    fn all(&self) -> [ParamId; 10] {
        [
            self.enc_w1,
            self.enc_b1,
            self.enc_w2,
            self.enc_b2,
            self.dec_w1,
            self.dec_b1,
            self.dec_w2,
            self.dec_b2,
            self.a,
            self.b,
        ]
    }

    /// Puts every parameter on `tape` as a leaf (converted to T).
    pub fn load<T: Real>(&self, tape: &mut Tape<T>, store: &ParamStore) -> NetVars {
        self.load_with(tape, store, None)
    }

    /// [`NetIds::load`] with an optional LSK block.
    pub fn load_with<T: Real>(
        &self,
        tape: &mut Tape<T>,
        store: &ParamStore,
        lsk: Option<&LskIds>,
    ) -> NetVars {
        let mut leaf = |id: ParamId| {
            let p = store.get(id);
            tape.leaf_with(p.rows, p.cols, |dst| {
                for (d, s) in dst.iter_mut().zip(&p.value) {
                    *d = T::from_f64(f64::from(*s));
                }
            })
        };
        let v: [Var; 10] = self.all().map(&mut leaf);
        let lsk = lsk.map(|l| (leaf(l.qa), leaf(l.qb)));
        NetVars {
            enc: [v[0], v[1], v[2], v[3]],
            dec: [v[4], v[5], v[6], v[7]],
            a: v[8],
            b: v[9],
            lsk,
            goal: None,
        }
    }

    /// Adds the tape's gradients of the loaded leaves into the store's gradients.
    pub fn accumulate<T: Real>(&self, tape: &Tape<T>, vars: &NetVars, store: &mut ParamStore) {
        self.accumulate_with(tape, vars, store, None)
    }

    /// [`NetIds::accumulate`] with an optional LSK block.
    pub fn accumulate_with<T: Real>(
        &self,
        tape: &Tape<T>,
        vars: &NetVars,
        store: &mut ParamStore,
        lsk: Option<&LskIds>,
    ) {
        if let (Some(ids), Some((qa, qb))) = (lsk, vars.lsk) {
            for (id, var) in [(ids.qa, qa), (ids.qb, qb)] {
                for (g, t) in store.get_mut(id).grad.iter_mut().zip(tape.grad(var)) {
                    *g += t.to_f64() as f32;
                }
            }
        }
        let leaves = [
            vars.enc[0],
            vars.enc[1],
            vars.enc[2],
            vars.enc[3],
            vars.dec[0],
            vars.dec[1],
            vars.dec[2],
            vars.dec[3],
            vars.a,
            vars.b,
        ];
        for (id, var) in self.all().into_iter().zip(leaves) {
            for (g, t) in store.get_mut(id).grad.iter_mut().zip(tape.grad(var)) {
                *g += t.to_f64() as f32;
            }
        }
    }
}

/// Ψ(x): `sigmoid(relu(x W1 + b1) W2 + b2)`.
pub fn encode<T: Real>(t: &mut Tape<T>, v: &NetVars, x: Var) -> Var {
    let h = t.dense(x, v.enc[0], v.enc[1], Act::Relu);
    t.dense(h, v.enc[2], v.enc[3], Act::Sigmoid)
}

/// Ψ⁻¹(z): `relu(z V1 + c1) V2 + c2`.
pub fn decode<T: Real>(t: &mut Tape<T>, v: &NetVars, z: Var) -> Var {
    let h = t.dense(z, v.dec[0], v.dec[1], Act::Relu);
    t.dense(h, v.dec[2], v.dec[3], Act::Identity)
}

/// One latent step `z · P_A + u · P_B`, or `z · P_A · Q_A + u · P_B · Q_B` with an LSK block.
pub fn koopman_step<T: Real>(t: &mut Tape<T>, v: &NetVars, z: Var, u: Var) -> Var {
    let mut za = t.matmul(z, v.a);
    let mut ub = t.matmul(u, v.b);
    if let Some((qa, qb)) = v.lsk {
        za = t.matmul(za, qa);
        ub = t.matmul(ub, qb);
    }
    t.add(za, ub)
}

/// Weights of the loss terms (docs/method.md defaults 0.1, 0.75, 0.75, and 0 for L5: the paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossWeights {
    /// L1, reconstruction.
    pub reconstruction: f64,
    /// L2, latent prediction.
    pub latent: f64,
    /// L3, decoded prediction.
    pub prediction: f64,
    /// L5, goal-oriented: `‖K (x − Ψ⁻¹(Ψ(x)))‖²` with the system's LQR gain (default 0).
    pub goal: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights { reconstruction: 0.1, latent: 0.75, prediction: 0.75, goal: 0.0 }
    }
}

/// The LQR gain of docs/plant.md in normalised units, `K_n[i] = K[i] · x_std[i] / u_scale`, so that
/// `K_n · e_n` is the input error (normalised) that a state error `e_n` (normalised) causes.
pub fn goal_gain(scenario: &slk_sim::Scenario, norm: &Normaliser) -> Result<[f64; 4], slk_sim::Error> {
    let k = scenario.rule_follower()?.lqr.gain();
    Ok(core::array::from_fn(|i| k[i] * norm.x_std[i] / norm.u_scale[0]))
}

/// The phase-1 loss terms of one batch.
#[derive(Debug, Clone, Copy)]
pub struct LossVars {
    /// The weighted total.
    pub total: Var,
    /// L1.
    pub l1: Var,
    /// L2 (mean over the horizon).
    pub l2: Var,
    /// L3 (mean over the horizon).
    pub l3: Var,
}

/// `w1 L1 + w2 L2 + w3 L3` for states `xs[0..=H]` and inputs `us[0..H]` (normalised, batch
/// rows). As docs/method.md writes them, each term is a squared norm ‖·‖² (summed over components)
/// averaged over samples; L2 and L3 also average the H steps of the true rollout
/// `z̃_{t+1} = z̃_t P_A + u_t P_B` from `z̃_0 = Ψ(x_0)`.
pub fn phase1_loss<T: Real>(
    t: &mut Tape<T>,
    v: &NetVars,
    xs: &[Var],
    us: &[Var],
    w: &LossWeights,
) -> LossVars {
    let h = us.len();
    assert_eq!(xs.len(), h + 1, "H inputs need H + 1 states");
    // mean over samples of ‖·‖² = (mean over entries) × components.
    let (p, d) = (T::from_f64(t.shape(xs[0]).1 as f64), T::from_f64(t.shape(v.a).0 as f64));
    let z0 = encode(t, v, xs[0]);
    let rec = decode(t, v, z0);
    let err = t.sub(xs[0], rec);
    let e = t.square(err);
    let l1 = t.mean(e);
    let l1 = t.scale(l1, p);
    // L5: the controller's view of the reconstruction error (one input, so the norm is |·|).
    let l5 = match v.goal {
        Some(k) if w.goal > 0.0 => {
            let ke = if t.shape(k) == t.shape(err) {
                // Each sample's own gain: the row sums of err ∘ K.
                let prod = t.mul(err, k);
                let cols = t.shape(err).1;
                let ones = t.input_with(cols, 1, |d| d.fill(T::from_f64(1.0)));
                t.matmul(prod, ones)
            } else {
                t.matmul(err, k)
            };
            let ke = t.square(ke);
            Some(t.mean(ke))
        }
        _ => None,
    };
    let mut z = z0;
    let (mut l2, mut l3): (Option<Var>, Option<Var>) = (None, None);
    for step in 0..h {
        z = koopman_step(t, v, z, us[step]);
        let zt = encode(t, v, xs[step + 1]);
        let e = t.sub(zt, z);
        let e = t.square(e);
        let m2 = t.mean(e);
        let m2 = t.scale(m2, d);
        let xt = decode(t, v, z);
        let e = t.sub(xs[step + 1], xt);
        let e = t.square(e);
        let m3 = t.mean(e);
        let m3 = t.scale(m3, p);
        l2 = Some(match l2 {
            None => m2,
            Some(acc) => t.add(acc, m2),
        });
        l3 = Some(match l3 {
            None => m3,
            Some(acc) => t.add(acc, m3),
        });
    }
    let inv_h = T::from_f64(1.0 / h as f64);
    let l2 = t.scale(l2.expect("H >= 1"), inv_h);
    let l3 = t.scale(l3.expect("H >= 1"), inv_h);
    let a = t.scale(l1, T::from_f64(w.reconstruction));
    let b = t.scale(l2, T::from_f64(w.latent));
    let c = t.scale(l3, T::from_f64(w.prediction));
    let ab = t.add(a, b);
    let mut total = t.add(ab, c);
    if let Some(l5) = l5 {
        let g = t.scale(l5, T::from_f64(w.goal));
        total = t.add(total, g);
    }
    LossVars { total, l1, l2, l3 }
}

/// How the states are scaled before training (docs/method.md#state-scale).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum StateScale {
    /// [`StateScale::Common`] for a fit whose latent is narrower than the state (d < 4) and
    /// has no goal-oriented loss (L5 = 0: the prediction task), [`StateScale::PerState`]
    /// otherwise; the default, measured (docs/method.md#state-scale).
    #[default]
    Auto,
    /// One scale for all four states, the root of their mean variance: the losses weigh the
    /// states as the NRMSE does (cart position and speed first).
    Common,
    /// Each state by its own standard deviation (a z-score; the paper's preset): the pole's
    /// angle weighs as much as the cart's position.
    PerState,
}

impl StateScale {
    /// The scale a fit with goal-loss weight `goal`, latent dimension `d` and state
    /// dimension `p` uses ([`StateScale::Auto`] resolved).
    pub fn resolve(self, goal: f64, d: usize, p: usize) -> StateScale {
        match self {
            StateScale::Auto if goal == 0.0 && d < p => StateScale::Common,
            StateScale::Auto => StateScale::PerState,
            s => s,
        }
    }
}

/// Normalisation stored with the model: `x_n = (x − mean) / std`, `u_n = u / u_scale`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    /// State means (p).
    pub x_mean: Vec<f64>,
    /// State standard deviations (p), > 0.
    pub x_std: Vec<f64>,
    /// Input scales (q), > 0.
    pub u_scale: Vec<f64>,
}

/// The deployable model of a trained network.
pub fn to_core_model(
    store: &ParamStore,
    ids: &NetIds,
    dims: NetDims,
    norm: &Normaliser,
) -> Result<slk_core::Model, slk_core::ModelError> {
    to_core_model_with(store, ids, None, dims, norm)
}

/// [`to_core_model`] with an optional LSK block (L_A = Q_Aᵀ, L_B = Q_Bᵀ).
pub fn to_core_model_with(
    store: &ParamStore,
    ids: &NetIds,
    lsk: Option<&LskIds>,
    dims: NetDims,
    norm: &Normaliser,
) -> Result<slk_core::Model, slk_core::ModelError> {
    let NetDims { q, d, .. } = dims;
    let v = |id: ParamId| store.get(id).value.as_slice();
    let transpose = |m: &[f32], rows: usize, cols: usize| -> Vec<f32> {
        (0..cols).flat_map(|j| (0..rows).map(move |i| m[i * cols + j])).collect()
    };
    let d_a = transpose(v(ids.a), d, d);
    let d_b = transpose(v(ids.b), q, d);
    let adapters = lsk.map(|l| (transpose(v(l.qa), d, d), transpose(v(l.qb), d, d)));
    let f32s = |x: &[f64]| x.iter().map(|&v| v as f32).collect::<Vec<_>>();
    let (x_mean, x_std, u_scale) = (f32s(&norm.x_mean), f32s(&norm.x_std), f32s(&norm.u_scale));
    slk_core::Model::from_parts(&slk_core::ModelParts {
        dims: slk_core::Dims { p: dims.p, q, d, h1: dims.h1 },
        x_mean: &x_mean,
        x_std: &x_std,
        u_scale: &u_scale,
        enc_w1: v(ids.enc_w1),
        enc_b1: v(ids.enc_b1),
        enc_w2: v(ids.enc_w2),
        enc_b2: v(ids.enc_b2),
        dec_w1: v(ids.dec_w1),
        dec_b1: v(ids.dec_b1),
        dec_w2: v(ids.dec_w2),
        dec_b2: v(ids.dec_b2),
        d_a: &d_a,
        d_b: &d_b,
        lsk: adapters.as_ref().map(|(a, b)| (a.as_slice(), b.as_slice())),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use slk_autodiff::gradcheck::grad_check_worst;

    /// The network's leaves from a grad-check input list: 10 parameters first.
    fn leaves(v: &[Var], lsk: Option<(Var, Var)>, goal: Option<Var>) -> NetVars {
        NetVars { enc: [v[0], v[1], v[2], v[3]], dec: [v[4], v[5], v[6], v[7]], a: v[8], b: v[9], lsk, goal }
    }

    #[test]
    fn whole_phase1_loss_matches_central_differences() {
        let dims = NetDims { p: 4, q: 1, d: 2, h1: 6 };
        let (store, _) = NetIds::init(dims, &mut ChaCha8Rng::seed_from_u64(3));
        // Inputs: every parameter, then 3 states and 2 inputs of a batch of 5 (H = 2).
        let mut inputs: Vec<(usize, usize, Vec<f64>)> = store
            .params
            .iter()
            .map(|p| (p.rows, p.cols, p.value.iter().map(|&v| f64::from(v)).collect()))
            .collect();
        let data = |n: usize, c: usize, s: u64| -> (usize, usize, Vec<f64>) {
            (
                n,
                c,
                (0..n * c)
                    .map(|i| (((i as u64 * 7919 + s * 104729) % 997) as f64 / 997.0 - 0.5) * 2.0)
                    .collect(),
            )
        };
        for s in 0..3 {
            inputs.push(data(5, 4, s));
        }
        for s in 3..5 {
            inputs.push(data(5, 1, s));
        }
        let err = grad_check_worst(&inputs, 1e-6, |t, v| {
            let nv = leaves(v, None, None);
            phase1_loss(t, &nv, &v[10..13], &v[13..15], &LossWeights::default()).total
        });
        assert!(err.rel < 1e-6, "phase-1 loss gradient: {err:?}");
        // The same with an LSK block (adapters away from the identity so they matter).
        let mut with = inputs.clone();
        with.push(data(2, 2, 7));
        with.push(data(2, 2, 8));
        let err = grad_check_worst(&with, 1e-6, |t, v| {
            let nv = leaves(v, Some((v[15], v[16])), None);
            phase1_loss(t, &nv, &v[10..13], &v[13..15], &LossWeights::default()).total
        });
        assert!(err.rel < 1e-6, "phase-2 loss gradient: {err:?}");
        // And with the goal-oriented term L5 on.
        let mut with_goal = inputs.clone();
        with_goal.push(data(4, 1, 9));
        // The loss is ~10× larger here, so is the round-off of its differences: a larger step.
        let err = grad_check_worst(&with_goal, 1e-5, |t, v| {
            let nv = leaves(v, None, Some(v[15]));
            phase1_loss(t, &nv, &v[10..13], &v[13..15], &LossWeights { goal: 10.0, ..Default::default() })
                .total
        });
        assert!(err.rel < 1e-6, "loss with L5 gradient: {err:?}");
        // And with each sample's own gain (the pooled shared baseline): a B × p gain.
        let mut per_sample = inputs.clone();
        per_sample.push(data(5, 4, 10));
        let err = grad_check_worst(&per_sample, 1e-5, |t, v| {
            let nv = leaves(v, None, Some(v[15]));
            phase1_loss(t, &nv, &v[10..13], &v[13..15], &LossWeights { goal: 10.0, ..Default::default() })
                .total
        });
        assert!(err.rel < 1e-6, "loss with per-sample L5 gradient: {err:?}");
    }

    #[test]
    fn l5_with_every_sample_given_one_gain_equals_l5_with_that_gain() {
        let mut t = Tape::<f64>::new();
        let vals = |n: usize, c: usize, s: u64| -> Vec<f64> {
            (0..n * c).map(|i| (((i as u64 * 7919 + s * 104729) % 997) as f64 / 997.0 - 0.5) * 2.0).collect()
        };
        let leaves_of = |t: &mut Tape<f64>| -> Vec<Var> {
            let shapes = [(4, 8), (1, 8), (8, 2), (1, 2), (2, 8), (1, 8), (8, 4), (1, 4), (2, 2), (1, 2)];
            let mut v: Vec<Var> =
                shapes.iter().enumerate().map(|(i, &(r, c))| t.leaf(r, c, &vals(r, c, i as u64))).collect();
            for s in 0..2 {
                v.push(t.leaf(5, 4, &vals(5, 4, 20 + s)));
            }
            v.push(t.leaf(5, 1, &vals(5, 1, 30)));
            v
        };
        let k = vals(4, 1, 40);
        let w = LossWeights { goal: 10.0, ..Default::default() };
        t.reset();
        let v = leaves_of(&mut t);
        let one = t.leaf(4, 1, &k);
        let a = phase1_loss(&mut t, &leaves(&v, None, Some(one)), &v[10..12], &v[12..13], &w).total;
        let a = t.value(a)[0];
        t.reset();
        let v = leaves_of(&mut t);
        let rows: Vec<f64> = (0..5).flat_map(|_| k.iter().copied()).collect();
        let each = t.leaf(5, 4, &rows);
        let b = phase1_loss(&mut t, &leaves(&v, None, Some(each)), &v[10..12], &v[12..13], &w).total;
        assert!((a - t.value(b)[0]).abs() < 1e-12 * a.abs().max(1.0), "{a} vs {}", t.value(b)[0]);
    }
}
