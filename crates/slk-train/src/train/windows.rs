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
    /// Every sample's normalised state and input, `REC` floats a sample, trajectory after
    /// trajectory (a trajectory's last state has no input: 0 there).
    samples: Vec<f32>,
    /// Each window's first sample, as its offset into `samples`.
    at: Vec<usize>,
}

const P: usize = 4;
const Q: usize = 1;
/// Floats per sample: the state, then the input.
const REC: usize = P + Q;
/// Windows ahead of the one gathered whose sample a batch's first pass asks the cache for.
const PREFETCH: usize = 8;

impl Windows {
    /// The windows of horizon `horizon` over `trajs`, normalised by `norm`.
    pub fn new(trajs: &[Trajectory], norm: &Normaliser, horizon: usize) -> Windows {
        let mut w = Windows { horizon, samples: Vec::new(), at: Vec::new() };
        for t in trajs {
            let first = w.samples.len();
            for (i, x) in t.states.iter().enumerate() {
                for j in 0..P {
                    w.samples.push(((x[j] - norm.x_mean[j]) / norm.x_std[j]) as f32);
                }
                w.samples.push(t.inputs.get(i).map_or(0.0, |u| (u / norm.u_scale[0]) as f32));
            }
            for k in 0..t.inputs.len().saturating_sub(horizon - 1) {
                w.at.push(first + k * REC);
            }
        }
        w
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.at.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.at.is_empty()
    }

    /// Puts the batch `idx` on the tape: `xs[t]` (B × p) for t = 0..=H, `us[t]` (B × q) for
    /// t < H. The Vecs are cleared and refilled (their capacity reused).
    pub fn batch<T: Real>(&self, tape: &mut Tape<T>, idx: &[usize], xs: &mut Vec<Var>, us: &mut Vec<Var>) {
        xs.clear();
        us.clear();
        let b = idx.len();
        for t in 0..=self.horizon {
            xs.push(tape.input_with(b, P, |dst| {
                for (i, (row, &w)) in dst.chunks_exact_mut(P).zip(idx).enumerate() {
                    if t == 0 {
                        self.prefetch(idx.get(i + PREFETCH).copied());
                    }
                    let at = self.at[w] + t * REC;
                    for (d, s) in row.iter_mut().zip(&self.samples[at..at + P]) {
                        *d = T::from_f64(f64::from(*s));
                    }
                }
            }));
        }
        for t in 0..self.horizon {
            us.push(tape.input_with(b, Q, |dst| {
                for (d, &w) in dst.iter_mut().zip(idx) {
                    *d = T::from_f64(f64::from(self.samples[self.at[w] + t * REC + P]));
                }
            }));
        }
    }

    /// Asks the cache for window `w`'s first sample (a batch's windows are read at random).
    #[inline(always)]
    fn prefetch(&self, w: Option<usize>) {
        #[cfg(target_arch = "x86_64")]
        if let Some(&at) = w.and_then(|w| self.at.get(w)) {
            use core::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
            let p = self.samples[at..].as_ptr();
            // SAFETY: a prefetch reads nothing and cannot fault; `p` points into `samples`.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(p.cast::<i8>()) };
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = w;
    }
}
