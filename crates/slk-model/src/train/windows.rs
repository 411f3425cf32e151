//! Training windows: normalised states and inputs of every trajectory, cut into windows of
//! H + 1 states, gathered into tape leaves batch by batch.

use slk_sim::Trajectory;

use crate::error::{Error, Result};
use crate::{Normaliser, StateScale};
use slk_autodiff::Real;
use slk_autodiff::{Tape, Var};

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

/// Every window (trajectory, start k) with k + H within the trajectory, over normalised data:
/// one record per window holding its H + 1 states and H inputs, so a shuffled batch reads one
/// place per window and the next batch's windows can be fetched ahead ([`Windows::prefetch`]).
/// The samples are thus held H + 1 times: 36 bytes a window at H = 1, 1 KB at the largest
/// horizon (50), about 20 MB for 100 trajectories of 251 steps.
#[derive(Debug, Clone)]
pub struct Windows {
    horizon: usize,
    /// Floats per record: (H + 1)·p states, then H·q inputs.
    width: usize,
    records: Vec<f32>,
    /// L5's gain of each window's own system (p floats a window, normalised units), when the
    /// windows pool systems with different gains; empty otherwise.
    gains: Vec<f32>,
}

const P: usize = 4;
const Q: usize = 1;

impl Windows {
    /// The windows of horizon `horizon` over `trajs`, normalised by `norm`.
    pub fn new(trajs: &[Trajectory], norm: &Normaliser, horizon: usize) -> Windows {
        Windows::build(trajs, norm, horizon, None)
    }

    /// [`Windows::new`] with L5's gain of each trajectory's own system (`gains[j]` for
    /// `trajs[j]`, normalised units): each window carries its trajectory's gain, and
    /// [`Windows::batch`] puts them on the tape. Errors when the counts differ.
    pub fn with_gains(
        trajs: &[Trajectory],
        norm: &Normaliser,
        horizon: usize,
        gains: &[[f64; 4]],
    ) -> Result<Windows> {
        if gains.len() != trajs.len() {
            return Err(Error::Data(format!(
                "{} gains for {} trajectories: one gain per trajectory",
                gains.len(),
                trajs.len()
            )));
        }
        Ok(Windows::build(trajs, norm, horizon, Some(gains)))
    }

    fn build(trajs: &[Trajectory], norm: &Normaliser, horizon: usize, gains: Option<&[[f64; 4]]>) -> Windows {
        let width = (horizon + 1) * P + horizon * Q;
        let mut records = Vec::new();
        let mut window_gains = Vec::new();
        let (mut states, mut inputs) = (Vec::new(), Vec::new());
        for t in trajs {
            states.clear();
            for x in &t.states {
                states.extend((0..P).map(|i| ((x[i] - norm.x_mean[i]) / norm.x_std[i]) as f32));
            }
            inputs.clear();
            inputs.extend(t.inputs.iter().map(|u| (u / norm.u_scale[0]) as f32));
            for k in 0..t.inputs.len().saturating_sub(horizon - 1) {
                records.extend_from_slice(&states[k * P..(k + horizon + 1) * P]);
                records.extend_from_slice(&inputs[k * Q..(k + horizon) * Q]);
            }
        }
        if let Some(gains) = gains {
            for (t, g) in trajs.iter().zip(gains) {
                let n = t.inputs.len().saturating_sub(horizon - 1);
                for _ in 0..n {
                    window_gains.extend(g.iter().map(|&k| k as f32));
                }
            }
        }
        Windows { horizon, width, records, gains: window_gains }
    }

    /// Whether each window carries its own system's L5 gain ([`Windows::with_gains`]).
    pub fn has_gains(&self) -> bool {
        !self.gains.is_empty()
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.records.len() / self.width
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    fn record(&self, w: usize) -> &[f32] {
        &self.records[w * self.width..][..self.width]
    }

    /// Asks the core to bring the windows `idx` into cache (the epoch names the next batch's
    /// before this batch's optimiser step, so their gather does not wait for the records the
    /// tape's traffic pushed out of cache). A hint only: nothing is read or changed.
    pub fn prefetch(&self, idx: &[usize]) {
        #[cfg(target_arch = "x86_64")]
        for &w in idx {
            let rec = self.record(w);
            // A record may straddle two cache lines: its first and last float name both.
            for at in [&rec[0], &rec[rec.len() - 1]] {
                // SAFETY: `at` is a reference into `records`; a prefetch reads nothing
                // architecturally and cannot fault.
                unsafe {
                    core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(
                        core::ptr::from_ref(at).cast(),
                    );
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = idx;
    }

    /// Puts the batch `idx` on the tape: `xs[t]` (B × p) for t = 0..=H, `us[t]` (B × q) for
    /// t < H; the Vecs are cleared and refilled (their capacity reused). With per-window gains
    /// ([`Windows::with_gains`]), returns them as one B × p leaf, row r the gain of window
    /// `idx[r]`.
    pub fn batch<T: Real>(
        &self,
        tape: &mut Tape<T>,
        idx: &[usize],
        xs: &mut Vec<Var>,
        us: &mut Vec<Var>,
    ) -> Option<Var> {
        xs.clear();
        us.clear();
        let b = idx.len();
        for t in 0..=self.horizon {
            xs.push(tape.input_with(b, P, |dst| {
                for (row, &w) in dst.chunks_exact_mut(P).zip(idx) {
                    put(row, &self.record(w)[t * P..][..P]);
                }
            }));
        }
        let inputs = (self.horizon + 1) * P;
        for t in 0..self.horizon {
            us.push(tape.input_with(b, Q, |dst| {
                for (d, &w) in dst.iter_mut().zip(idx) {
                    *d = T::from_f64(f64::from(self.record(w)[inputs + t * Q]));
                }
            }));
        }
        self.has_gains().then(|| {
            tape.input_with(b, P, |dst| {
                for (row, &w) in dst.chunks_exact_mut(P).zip(idx) {
                    put(row, &self.gains[w * P..][..P]);
                }
            })
        })
    }
}

/// `dst = src` in `T`: one copy when `T` is f32 (a row in one store, not one per float).
fn put<T: Real>(dst: &mut [T], src: &[f32]) {
    match T::as_f32_mut(dst) {
        Some(d) => d.copy_from_slice(src),
        None => dst.iter_mut().zip(src).for_each(|(d, s)| *d = T::from_f64(f64::from(*s))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::StateScale;

    fn trajectories() -> Vec<Trajectory> {
        (0..3)
            .map(|i| {
                let steps = 7 + 3 * i;
                let states = (0..=steps)
                    .map(|k| core::array::from_fn(|j| (100 * i + 10 * k + j) as f64 * 0.37 - 4.0))
                    .collect();
                let inputs = (0..steps).map(|k| (50 * i + k) as f64 * 0.11 - 1.0).collect();
                Trajectory { states, inputs }
            })
            .collect()
    }

    #[test]
    fn each_window_carries_its_trajectorys_gain() {
        let trajs = trajectories();
        let norm = Normaliser::fit(&trajs, StateScale::PerState).unwrap();
        let gains: Vec<[f64; 4]> =
            (0..3).map(|i| core::array::from_fn(|j| (10 * i + j) as f64 + 0.5)).collect();
        assert!(Windows::with_gains(&trajs, &norm, 2, &gains[..2]).is_err(), "one gain per trajectory");
        let w = Windows::with_gains(&trajs, &norm, 2, &gains).unwrap();
        assert!(w.has_gains() && !Windows::new(&trajs, &norm, 2).has_gains());
        // Windows in trajectory order: 6, 9 and 12 of horizon 2.
        let owner: Vec<usize> = (0..3).flat_map(|i| core::iter::repeat_n(i, 6 + 3 * i)).collect();
        assert_eq!(w.len(), owner.len());
        let idx = [0, 7, owner.len() - 1, 6, 5];
        let mut tape = Tape::<f32>::new();
        let (mut xs, mut us) = (Vec::new(), Vec::new());
        let g = w.batch(&mut tape, &idx, &mut xs, &mut us).expect("gains");
        assert_eq!(tape.shape(g), (idx.len(), P));
        assert!(!tape.needs_grad(g));
        for (r, &i) in idx.iter().enumerate() {
            let want: Vec<f32> = gains[owner[i]].iter().map(|&k| k as f32).collect();
            assert_eq!(&tape.value(g)[r * P..(r + 1) * P], &want[..], "row {r}");
        }
    }

    #[test]
    fn batch_rows_are_the_windows_normalised_samples() {
        let trajs = trajectories();
        let norm = Normaliser::fit(&trajs, StateScale::PerState).unwrap();
        for h in [1, 3] {
            let w = Windows::new(&trajs, &norm, h);
            let all: Vec<(usize, usize)> = trajs
                .iter()
                .enumerate()
                .flat_map(|(i, t)| (0..=t.inputs.len() - h).map(move |k| (i, k)))
                .collect();
            assert_eq!(w.len(), all.len());
            // Out of order, with a repeat, and twice on one tape (the second batch's leaves follow).
            let idx = [5, 0, all.len() - 1, 9, 5, 2];
            let mut tape = Tape::<f32>::new();
            let (mut xs, mut us) = (Vec::new(), Vec::new());
            assert!(w.batch(&mut tape, &idx[..2], &mut xs, &mut us).is_none(), "no gains asked for");
            // A hint only: the batch after it reads what it would have read.
            w.prefetch(&idx);
            w.batch(&mut tape, &idx, &mut xs, &mut us);
            assert_eq!((xs.len(), us.len()), (h + 1, h));
            for (r, &i) in idx.iter().enumerate() {
                let (ti, k) = all[i];
                for (t, &v) in xs.iter().enumerate() {
                    assert_eq!(tape.shape(v), (idx.len(), P));
                    assert!(!tape.needs_grad(v));
                    let want: Vec<f32> = (0..P)
                        .map(|j| ((trajs[ti].states[k + t][j] - norm.x_mean[j]) / norm.x_std[j]) as f32)
                        .collect();
                    assert_eq!(&tape.value(v)[r * P..(r + 1) * P], &want[..], "x row {r} step {t}");
                }
                for (t, &v) in us.iter().enumerate() {
                    assert_eq!(tape.shape(v), (idx.len(), Q));
                    let want = (trajs[ti].inputs[k + t] / norm.u_scale[0]) as f32;
                    assert_eq!(tape.value(v)[r], want, "u row {r} step {t}");
                }
            }
        }
    }
}
