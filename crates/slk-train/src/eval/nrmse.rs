//! The evaluation of docs/protocol.md: NRMSE at prediction depths on test trajectories, for the latent
//! model and for the honest floors (persistence and DMDc on raw states).

use nalgebra::{DMatrix, Matrix4, Vector4};
use serde::{Deserialize, Serialize};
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
    let mut out = [[f64::NAN; 4]; N];
    let d = model.dims().d;
    if z0.len() != d {
        return out;
    }
    let (mut z, mut next) = ([0f32; 16], [0f32; 16]);
    z[..d].copy_from_slice(z0);
    let read = |z: &[f32], done: usize, out: &mut [State; N]| {
        for (o, _) in out.iter_mut().zip(steps).filter(|(_, s)| *s == done) {
            let mut x = [0f32; 4];
            if model.decode(z, &mut x).is_ok() {
                *o = x.map(f64::from);
            }
        }
    };
    read(&z[..d], 0, &mut out);
    for (k, &u) in us.iter().enumerate() {
        if model.predict(&z[..d], &[u as f32], &mut next[..d]).is_err() {
            return out;
        }
        z[..d].copy_from_slice(&next[..d]);
        read(&z[..d], k + 1, &mut out);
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
