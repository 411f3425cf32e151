//! The evaluation of docs/protocol.md: NRMSE at prediction depths on test trajectories, for the latent
//! model and for the honest floors (persistence and DMDc on raw states).

use nalgebra::{DMatrix, Matrix4, Vector4};
use serde::{Deserialize, Serialize};
use slk_core::layout::MAX_D;
use slk_sim::{State, Trajectory};

use crate::error::{Error, Result};

/// `‖max(x) − min(x)‖₂` over every state of `trajs` (the NRMSE's normaliser).
pub fn state_range(trajs: &[Trajectory]) -> f64 {
    let (mut lo, mut hi) = ([f64::INFINITY; 4], [f64::NEG_INFINITY; 4]);
    for x in trajs.iter().flat_map(|t| &t.states) {
        for i in 0..4 {
            lo[i] = lo[i].min(x[i]);
            hi[i] = hi[i].max(x[i]);
        }
    }
    (0..4).map(|i| (hi[i] - lo[i]).powi(2)).sum::<f64>().sqrt()
}

/// `100 · sqrt(mean_k ‖x̃_{k+t} − x_{k+t}‖²) / range` over every start k with k + t in the
/// trajectory, where `predict(x_k, u_k..u_{k+t−1})` gives x̃_{k+t}.
pub fn nrmse(
    trajs: &[Trajectory],
    depth: usize,
    range: f64,
    mut predict: impl FnMut(&State, &[f64]) -> State,
) -> f64 {
    let (mut sq, mut n) = (0.0, 0usize);
    for t in trajs {
        for k in 0..t.inputs.len().saturating_sub(depth - 1) {
            let pred = predict(&t.states[k], &t.inputs[k..k + depth]);
            let truth = &t.states[k + depth];
            sq += (0..4).map(|i| (pred[i] - truth[i]).powi(2)).sum::<f64>();
            n += 1;
        }
    }
    if n == 0 { f64::NAN } else { 100.0 * (sq / n as f64).sqrt() / range }
}

/// Prediction by the deployable model: encode, roll the latent with the true inputs, decode.
pub fn latent_predict(model: &slk_core::Model, x: &State, us: &[f64]) -> State {
    let d = model.dims().d;
    let mut z = [0f32; 16];
    if model.encode(&x.map(|v| v as f32), &mut z[..d]).is_err() {
        return [f64::NAN; 4];
    }
    latent_rollout(model, &z[..d], us)
}

/// The decoded state after rolling the latent `z` forward with the inputs `us` (NaN where
/// the model refuses).
pub fn latent_rollout(model: &slk_core::Model, z0: &[f32], us: &[f64]) -> State {
    latent_rollout_at(model, z0, us, [us.len()])[0]
}

/// [`latent_rollout`] read after each of `steps` inputs, from one rollout: the decoded state
/// after the first `steps[i]` inputs of `us` (NaN where the model refuses or `us` is shorter).
pub fn latent_rollout_at<const N: usize>(
    model: &slk_core::Model,
    z0: &[f32],
    us: &[f64],
    steps: [usize; N],
) -> [State; N] {
    /// Latent values rolled out per call of [`slk_core::Model::predict_n`].
    const SEGMENT: usize = 128;
    let mut out = [[f64::NAN; 4]; N];
    let d = model.dims().d;
    if z0.len() != d {
        return out;
    }
    let read = |z: &[f32], done: usize, out: &mut [State; N]| {
        for (o, _) in out.iter_mut().zip(steps).filter(|(_, s)| *s == done) {
            let mut x = [0f32; 4];
            if model.decode(z, &mut x).is_ok() {
                *o = x.map(f64::from);
            }
        }
    };
    read(z0, 0, &mut out);
    if model.dims().q != 1 {
        return out; // one input a step: a model of more refuses every step
    }
    // Only the inputs up to the deepest step read, in segments of checked rollouts, each step
    // the arithmetic of `Model::predict`, and stopping where a loop of it stops: before an
    // input that is not finite as f32, and at a latent that is not (one that turns non-finite
    // inside a segment stays so, and the decoder refuses it).
    let need = steps.iter().copied().max().unwrap_or(0).min(us.len());
    let (mut z, mut u, mut zs) = ([0f32; MAX_D], [0f32; SEGMENT], [0f32; SEGMENT]);
    z[..d].copy_from_slice(z0);
    let mut done = 0;
    while done < need {
        let mut n = (need - done).min(SEGMENT / d);
        u[..n].iter_mut().zip(&us[done..done + n]).for_each(|(a, &b)| *a = b as f32);
        let refused = u[..n].iter().position(|v| !v.is_finite());
        n = refused.unwrap_or(n);
        if n > 0 {
            if model.predict_n(&z[..d], &u[..n], &mut zs[..n * d]).is_err() {
                return out;
            }
            for (t, zt) in zs[..n * d].chunks_exact(d).enumerate() {
                read(zt, done + t + 1, &mut out);
            }
            z[..d].copy_from_slice(&zs[(n - 1) * d..n * d]);
        }
        if refused.is_some() {
            return out;
        }
        done += n;
    }
    out
}

/// A linear model `x_{k+1} = A x_k + B u_k` fitted by least squares on raw states (DMDc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dmdc {
    /// A (4 × 4, row-major).
    pub a: [[f64; 4]; 4],
    /// B (4).
    pub b: [f64; 4],
}

impl Dmdc {
    /// Least squares over every transition of `trajs` (SVD, so rank deficiency is handled).
    pub fn fit(trajs: &[Trajectory]) -> Result<Dmdc> {
        let n: usize = trajs.iter().map(|t| t.inputs.len()).sum();
        if n < 5 {
            return Err(Error::Data(format!("DMDc needs at least 5 transitions, has {n}")));
        }
        let mut phi = DMatrix::<f64>::zeros(n, 5);
        let mut y = DMatrix::<f64>::zeros(n, 4);
        let mut r = 0;
        for t in trajs {
            for k in 0..t.inputs.len() {
                for i in 0..4 {
                    phi[(r, i)] = t.states[k][i];
                    y[(r, i)] = t.states[k + 1][i];
                }
                phi[(r, 4)] = t.inputs[k];
                r += 1;
            }
        }
        let theta = phi
            .svd(true, true)
            .solve(&y, 1e-12)
            .map_err(|e| Error::Data(format!("DMDc least squares failed: {e}")))?;
        let mut a = [[0.0; 4]; 4];
        let mut b = [0.0; 4];
        for i in 0..4 {
            for j in 0..4 {
                a[i][j] = theta[(j, i)];
            }
            b[i] = theta[(4, i)];
        }
        Ok(Dmdc { a, b })
    }

    /// The spectral radius of A: how fast the model's open-loop error grows per period.
    pub fn spectral_radius(&self) -> f64 {
        let a = nalgebra::Matrix4::from_fn(|i, j| self.a[i][j]);
        a.complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max)
    }

    /// The rollout from `x` with inputs `us`.
    pub fn predict(&self, x: &State, us: &[f64]) -> State {
        self.predict_at(x, us, [us.len()])[0]
    }

    /// [`Dmdc::predict`] read after each of `steps` inputs, from one rollout (NaN where `us`
    /// is shorter).
    pub fn predict_at<const N: usize>(&self, x: &State, us: &[f64], steps: [usize; N]) -> [State; N] {
        let a = Matrix4::from_fn(|i, j| self.a[i][j]);
        let b = Vector4::from_column_slice(&self.b);
        let mut v = Vector4::from_column_slice(x);
        let mut out = [[f64::NAN; 4]; N];
        let read = |v: &Vector4<f64>, done: usize, out: &mut [State; N]| {
            for (o, _) in out.iter_mut().zip(steps).filter(|(_, s)| *s == done) {
                *o = [v[0], v[1], v[2], v[3]];
            }
        };
        read(&v, 0, &mut out);
        for (k, &u) in us.iter().enumerate() {
            v = a * v + b * u;
            read(&v, k + 1, &mut out);
        }
        out
    }
}

/// NRMSE of one method at each depth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NrmseRow {
    /// Method name.
    pub method: String,
    /// NRMSE (%) at each of the table's depths.
    pub values: Vec<f64>,
}

/// An NRMSE table: methods × depths, floors included.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NrmseTable {
    /// Prediction depths (columns).
    pub depths: Vec<usize>,
    /// Rows.
    pub rows: Vec<NrmseRow>,
}

impl NrmseTable {
    /// Persistence and DMDc rows (DMDc fitted on `train`) on `test`.
    pub fn floors(train: &[Trajectory], test: &[Trajectory], depths: &[usize]) -> Result<NrmseTable> {
        let range = state_range(test);
        let dmdc = Dmdc::fit(train)?;
        let rows = vec![
            NrmseRow {
                method: "persistence".into(),
                values: depths.iter().map(|&t| nrmse(test, t, range, |x, _| *x)).collect(),
            },
            NrmseRow {
                method: "DMDc (full state)".into(),
                values: depths.iter().map(|&t| nrmse(test, t, range, |x, us| dmdc.predict(x, us))).collect(),
            },
        ];
        Ok(NrmseTable { depths: depths.to_vec(), rows })
    }

    /// Adds a row for a latent model.
    pub fn add_model(&mut self, name: &str, model: &slk_core::Model, test: &[Trajectory]) {
        let range = state_range(test);
        let values = self
            .depths
            .iter()
            .map(|&t| nrmse(test, t, range, |x, us| latent_predict(model, x, us)))
            .collect();
        self.rows.push(NrmseRow { method: name.into(), values });
    }

    /// The table as Markdown.
    pub fn markdown(&self) -> String {
        let mut s = String::from("| method |");
        for d in &self.depths {
            s += &format!(" depth {d} |");
        }
        s += "\n|---|";
        s += &"---|".repeat(self.depths.len());
        s += "\n";
        for r in &self.rows {
            s += &format!("| {} |", r.method);
            for v in &r.values {
                s += &format!(" {v:.3} % |");
            }
            s += "\n";
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use slk_core::Dims;
    use slk_core::testing::random_model;

    /// The rollout as a loop of `Model::predict`, read after each step (the reference).
    fn stepwise<const N: usize>(
        model: &slk_core::Model,
        z0: &[f32],
        us: &[f64],
        steps: [usize; N],
    ) -> [State; N] {
        let mut out = [[f64::NAN; 4]; N];
        let d = model.dims().d;
        let read = |z: &[f32], done: usize, out: &mut [State; N]| {
            for (o, _) in out.iter_mut().zip(steps).filter(|(_, s)| *s == done) {
                let mut x = [0f32; 4];
                if model.decode(z, &mut x).is_ok() {
                    *o = x.map(f64::from);
                }
            }
        };
        if z0.len() != d {
            return out;
        }
        let mut z = z0.to_vec();
        read(&z, 0, &mut out);
        for (k, &u) in us.iter().enumerate() {
            let mut next = vec![0f32; d];
            if model.predict(&z, &[u as f32], &mut next).is_err() {
                return out;
            }
            z = next;
            read(&z, k + 1, &mut out);
        }
        out
    }

    fn bits<const N: usize>(s: [State; N]) -> Vec<u64> {
        s.iter().flatten().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn the_segmented_rollout_equals_a_loop_of_single_steps_bit_for_bit() {
        for d in [1usize, 2, 4] {
            let model = random_model(Dims { p: 4, q: 1, d, h1: 32 }, d == 2, 7 + d as u64);
            let z0: Vec<f32> = (0..d).map(|i| 0.3 - 0.2 * i as f32).collect();
            let smooth: Vec<f64> = (0..150).map(|k| (k as f64 * 0.37).sin() * 2.0).collect();
            // An input that is not finite as f32, and one that is not finite at all, part-way.
            let mut bad = smooth.clone();
            bad[41] = 1e300;
            let mut nan = smooth.clone();
            nan[5] = f64::NAN;
            for us in [&smooth[..], &smooth[..20], &smooth[..0], &bad[..], &nan[..]] {
                for steps in [[0, 1, 10], [10, 20, 20], [31, 32, 33], [20, 64, 149], [5, 150, 400]] {
                    let want = stepwise(&model, &z0, us, steps);
                    let got = latent_rollout_at(&model, &z0, us, steps);
                    assert_eq!(bits(got), bits(want), "d = {d}, {} inputs, steps {steps:?}", us.len());
                }
            }
            // A latent of the wrong width, and one that is not finite, are refused.
            let wrong = vec![0.1f32; d + 1];
            assert!(latent_rollout_at(&model, &wrong, &smooth, [0, 10]).iter().flatten().all(|v| v.is_nan()));
            let mut inf = z0.clone();
            inf[0] = f32::INFINITY;
            assert_eq!(
                bits(latent_rollout_at(&model, &inf, &smooth, [0, 10])),
                bits(stepwise(&model, &inf, &smooth, [0, 10]))
            );
        }
    }

    /// A latent step that multiplies by 1000 overflows inside the first segment: the depths
    /// past it are refused, as the step-by-step loop refuses them.
    #[test]
    fn a_latent_that_overflows_inside_a_segment_is_refused_past_it() {
        use rand::SeedableRng;
        use slk_model::{NetDims, NetIds, Normaliser, StateScale, to_core_model};
        let data = slk_sim::Dataset::generate(
            &slk_sim::Scenario::paper(1).unwrap(),
            &slk_sim::DatasetConfig { trajectories: 2, ..Default::default() },
            3,
        )
        .unwrap();
        let norm = Normaliser::fit(&data.train, StateScale::PerState).unwrap();
        let dims = NetDims { p: 4, q: 1, d: 2, h1: 32 };
        let (mut store, ids) = NetIds::init(dims, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        store.get_mut(ids.a).value = vec![1000.0, 0.0, 0.0, 1000.0];
        let model = to_core_model(&store, &ids, dims, &norm).unwrap();
        let us = vec![0.5; 60];
        let steps = [3, 10, 20, 45];
        let want = stepwise(&model, &[0.3, 0.6], &us, steps);
        assert!(want[0].iter().all(|v| v.is_finite()), "a few steps are still finite: {want:?}");
        assert!(want[2].iter().all(|v| v.is_nan()), "the latent overflowed by step 20: {want:?}");
        assert_eq!(bits(latent_rollout_at(&model, &[0.3, 0.6], &us, steps)), bits(want));
    }
}
