//! The closed-form Koopman step after a fit: the least-squares latent pair over the trained
//! encoder's coordinates of the training data (Korda and Mezić's fit, on a learned lifting)
//! written back into the network, as D_A and D_B in phase 1, or as the LSK adapters L_A and L_B
//! (D_A, D_B frozen) in phase 2. Gradient descent leaves the pair biased towards the policy
//! that collected the data (measured: K_A's spectral radius 5–10 % above the plant's after
//! phase 2); the least-squares pair recovers the plant's linearisation through the encoder.

use nalgebra::{DMatrix, DVector};
use slk_core::Model;
use slk_sim::Trajectory;

use crate::error::{Error, Result};
use crate::{LskIds, NetDims, NetIds, Normaliser, ParamStore, to_core_model_with};

/// Ridge of the refit, relative to the transition count (a guard against collinear latents).
pub(crate) const REFIT_RIDGE: f64 = 1e-8;

/// Replaces the latent pair of `store` by the least-squares one over `trajs` (ridge `lambda`).
pub(crate) fn refit_koopman(
    store: &mut ParamStore,
    ids: &NetIds,
    lsk: Option<&LskIds>,
    dims: NetDims,
    norm: &Normaliser,
    trajs: &[Trajectory],
    lambda: f64,
) -> Result<()> {
    let d = dims.d;
    let model = to_core_model_with(store, ids, lsk, dims, norm)?;
    let (a_ls, b_ls) = least_squares_koopman(&model, trajs, lambda)?;
    // Column convention z' = A z + B u (u physical); the tape's rows are z'ᵀ = zᵀ P_A Q_A +
    // u_nᵀ P_B Q_B with u_n = u / u_scale, so B_n = B · u_scale.
    let a_ls = DMatrix::from_row_slice(d, d, &a_ls);
    let b_n = DVector::from_vec(b_ls.iter().map(|v| v * norm.u_scale[0]).collect());
    let set = |store: &mut ParamStore, id, m: &DMatrix<f64>| {
        // Stored row-major, rows × cols as the parameter's shape.
        let p = store.get_mut(id);
        for r in 0..p.rows {
            for c in 0..p.cols {
                p.value[r * p.cols + c] = m[(r, c)] as f32;
            }
        }
    };
    let get = |store: &ParamStore, id| {
        let p = store.get(id);
        DMatrix::from_fn(p.rows, p.cols, |r, c| f64::from(p.value[r * p.cols + c]))
    };
    let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
    match lsk {
        None => {
            // P_A = A_lsᵀ, P_B = B_nᵀ.
            set(store, ids.a, &a_ls.transpose());
            set(store, ids.b, &DMatrix::from_row_slice(1, d, b_n.as_slice()));
        }
        Some(l) => {
            // Effective A = Q_Aᵀ P_Aᵀ: Q_A = P_A⁻¹ A_lsᵀ.
            let p_a = get(store, ids.a);
            let inv = p_a
                .clone()
                .try_inverse()
                .ok_or_else(|| Error::Data("refit: the frozen D_A is singular".into()))?;
            let q_a = inv * a_ls.transpose();
            // Effective B = Q_Bᵀ b_s (b_s = P_Bᵀ): the smallest change of Q_B that gives B_n.
            let b_s = get(store, ids.b).transpose();
            let q_b_t = get(store, l.qb).transpose();
            let ss = b_s.norm_squared();
            if ss == 0.0 {
                return Err(Error::Data("refit: the frozen D_B is zero".into()));
            }
            let residual = DMatrix::from_column_slice(d, 1, b_n.as_slice()) - &q_b_t * &b_s;
            let q_b = (q_b_t + residual * b_s.transpose() / ss).transpose();
            if !(finite(&q_a) && finite(&q_b)) {
                return Err(Error::Data("refit: the least-squares adapters are not finite".into()));
            }
            set(store, l.qa, &q_a);
            set(store, l.qb, &q_b);
        }
    }
    Ok(())
}

/// The least-squares latent pair `z_{k+1} ≈ A z_k + B u_k` over `model`'s encoding of every
/// transition of `trajs` (ridge `lambda` on the normal equations); (A d×d, B d×1) row-major.
pub fn least_squares_koopman(
    model: &Model,
    trajs: &[Trajectory],
    lambda: f64,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let d = model.dims().d;
    let n = d + 1;
    let mut g = DMatrix::<f64>::zeros(n, n);
    let mut c = DMatrix::<f64>::zeros(n, d);
    let (mut z, mut z1) = (vec![0f32; d], vec![0f32; d]);
    let mut count = 0usize;
    for t in trajs {
        for (k, &u) in t.inputs.iter().enumerate() {
            model.encode(&t.states[k].map(|v| v as f32), &mut z)?;
            model.encode(&t.states[k + 1].map(|v| v as f32), &mut z1)?;
            let phi: Vec<f64> = z.iter().map(|&v| f64::from(v)).chain([u]).collect();
            for i in 0..n {
                for j in 0..n {
                    g[(i, j)] += phi[i] * phi[j];
                }
                for j in 0..d {
                    c[(i, j)] += phi[i] * f64::from(z1[j]);
                }
            }
            count += 1;
        }
    }
    if count < 2 * n {
        return Err(Error::Data(format!(
            "least-squares latent pair needs {} transitions, has {count}",
            2 * n
        )));
    }
    for i in 0..n {
        g[(i, i)] += lambda * count as f64;
    }
    let theta = g
        .cholesky()
        .ok_or_else(|| Error::Data("least-squares latent pair: singular normal equations".into()))?
        .solve(&c);
    // theta is n × d: rows are [A row-blocks (z part); B (u part)] transposed.
    let a = (0..d).flat_map(|i| (0..d).map(move |j| (i, j))).map(|(i, j)| theta[(j, i)]).collect();
    let b = (0..d).map(|i| theta[(d, i)]).collect();
    Ok((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LskIds;
    use rand::SeedableRng;
    use slk_sim::{Dataset, DatasetConfig, Scenario};

    #[test]
    fn the_exported_model_carries_the_least_squares_pair_with_and_without_adapters() {
        let data = Dataset::generate(
            &Scenario::paper(2).unwrap(),
            &DatasetConfig { trajectories: 10, ..Default::default() },
            3,
        )
        .unwrap();
        let norm = Normaliser::fit(&data.train, crate::StateScale::PerState).unwrap();
        let dims = NetDims { p: 4, q: 1, d: 3, h1: 8 };
        for with_lsk in [false, true] {
            let (mut store, ids) = NetIds::init(dims, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
            let lsk = with_lsk.then(|| LskIds::add_identity(&mut store, dims.d));
            refit_koopman(&mut store, &ids, lsk.as_ref(), dims, &norm, &data.train, 1e-9).unwrap();
            let m = to_core_model_with(&store, &ids, lsk.as_ref(), dims, &norm).unwrap();
            let (a, b) = least_squares_koopman(&m, &data.train, 1e-9).unwrap();
            for (x, y) in m.koopman_a().iter().zip(&a) {
                assert!((f64::from(*x) - y).abs() < 1e-4 * (1.0 + y.abs()), "lsk {with_lsk}: {x} vs {y}");
            }
            for (x, y) in m.koopman_b().iter().zip(&b) {
                assert!((f64::from(*x) - y).abs() < 1e-4 * (1.0 + y.abs()), "lsk {with_lsk}: {x} vs {y}");
            }
        }
    }
}
