//! Training windows: normalised states and inputs of every trajectory, cut into windows of
//! H + 1 states, gathered into tape leaves batch by batch.

use slk_sim::Trajectory;

use crate::autodiff::Real;
use crate::autodiff::{Tape, Var};
use crate::error::{Error, Result};
use crate::model::{Normaliser, StateScale};

impl Normaliser {
    /// State means and scales (each state's standard deviation, or one common scale, as
    /// `scale` says; `Auto` is taken as common) and the input scale (standard deviation) over
    /// `trajs`; a zero spread becomes 1.
    pub fn fit(trajs: &[Trajectory], scale: StateScale) -> Result<Normaliser> {
        let n: usize = trajs.iter().map(|t| t.states.len()).sum();
        let m: usize = trajs.iter().map(|t| t.inputs.len()).sum();
        if n == 0 || m == 0 {
            return Err(Error::Data("no samples to fit the normalisation on".into()));
        }
        let mut mean = [0.0f64; 4];
        for x in trajs.iter().flat_map(|t| &t.states) {
            for i in 0..4 {
                mean[i] += x[i] / n as f64;
            }
        }
        let mut var = [0.0f64; 4];
        for x in trajs.iter().flat_map(|t| &t.states) {
            for i in 0..4 {
                var[i] += (x[i] - mean[i]).powi(2) / n as f64;
            }
        }
        let u_mean: f64 = trajs.iter().flat_map(|t| &t.inputs).sum::<f64>() / m as f64;
        let u_var: f64 =
            trajs.iter().flat_map(|t| &t.inputs).map(|u| (u - u_mean).powi(2)).sum::<f64>() / m as f64;
        let spread = |v: f64| if v > 0.0 && v.is_finite() { v.sqrt() } else { 1.0 };
        let x_std = match scale {
            StateScale::PerState => var.iter().map(|&v| spread(v)).collect(),
            StateScale::Common | StateScale::Auto => vec![spread(var.iter().sum::<f64>() / 4.0); 4],
        };
        Ok(Normaliser { x_mean: mean.to_vec(), x_std, u_scale: vec![spread(u_var)] })
    }
}

/// Every window (trajectory, start k) with k + H within the trajectory, over normalised data.
#[derive(Debug, Clone)]
pub struct Windows {
    horizon: usize,
    states: Vec<f32>,
    inputs: Vec<f32>,
    state_off: Vec<usize>,
    input_off: Vec<usize>,
    starts: Vec<(u32, u32)>,
}

const P: usize = 4;
const Q: usize = 1;

impl Windows {
    /// The windows of horizon `horizon` over `trajs`, normalised by `norm`.
    pub fn new(trajs: &[Trajectory], norm: &Normaliser, horizon: usize) -> Windows {
        let mut w = Windows {
            horizon,
            states: Vec::new(),
            inputs: Vec::new(),
            state_off: Vec::new(),
            input_off: Vec::new(),
            starts: Vec::new(),
        };
        for (ti, t) in trajs.iter().enumerate() {
            w.state_off.push(w.states.len());
            w.input_off.push(w.inputs.len());
            for x in &t.states {
                for i in 0..P {
                    w.states.push(((x[i] - norm.x_mean[i]) / norm.x_std[i]) as f32);
                }
            }
            for u in &t.inputs {
                w.inputs.push((u / norm.u_scale[0]) as f32);
            }
            for k in 0..t.inputs.len().saturating_sub(horizon - 1) {
                w.starts.push((ti as u32, k as u32));
            }
        }
        w
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.starts.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.starts.is_empty()
    }

    /// Puts the batch `idx` on the tape: `xs[t]` (B × p) for t = 0..=H, `us[t]` (B × q) for
    /// t < H. The Vecs are cleared and refilled (their capacity reused).
    pub fn batch<T: Real>(&self, tape: &mut Tape<T>, idx: &[usize], xs: &mut Vec<Var>, us: &mut Vec<Var>) {
        xs.clear();
        us.clear();
        let b = idx.len();
        for t in 0..=self.horizon {
            xs.push(tape.input_with(b, P, |dst| {
                for (row, &w) in dst.chunks_exact_mut(P).zip(idx) {
                    let (ti, k) = self.starts[w];
                    let at = self.state_off[ti as usize] + (k as usize + t) * P;
                    for (d, s) in row.iter_mut().zip(&self.states[at..at + P]) {
                        *d = T::from_f64(f64::from(*s));
                    }
                }
            }));
        }
        for t in 0..self.horizon {
            us.push(tape.input_with(b, Q, |dst| {
                for (d, &w) in dst.iter_mut().zip(idx) {
                    let (ti, k) = self.starts[w];
                    *d = T::from_f64(f64::from(self.inputs[self.input_off[ti as usize] + k as usize + t]));
                }
            }));
        }
    }
}
