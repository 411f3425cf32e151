//! Plant-side tracking of the buffered plan (docs/control.md#tracking): each downlink packet
//! also carries the controller's estimate the plan starts from; the actuator rolls that
//! reference forward with the plan's inputs through the model it shares with the controller,
//! and applies the planned input corrected by its controller's own local law on the difference
//! between what the sensor measures and the reference: `u = u_plan − K (m − m_ref)`.
//!
//! The deviation then obeys `δ' = (A − B K) δ` (for the latent MPC and the floor, K the model's
//! LQR gain), so a plan computed from a stale or predicted estimate, or played through a
//! downlink gap, still acts on the plant's true state. This puts a linear feedback at the
//! plant; the controller does not learn the correction, and its estimate through uplink gaps
//! propagates with the planned inputs.

use slk_core::Model;

use crate::Dmdc;
use crate::error::Result;

/// The local law the actuator corrects with.
#[derive(Debug, Clone)]
pub enum TrackLaw<'a> {
    /// `−K (z − z_ref)` on the latent, K the latent model's LQR gain (the latent MPC).
    Latent {
        /// The model the reference rolls with.
        model: &'a Model,
        /// K (d values).
        gain: Vec<f64>,
    },
    /// `−K (Ψ⁻¹(z) − Ψ⁻¹(z_ref))`, K the system's LQR gain (the decoded-state LQR).
    Decoded {
        /// The model the reference rolls with and decodes through.
        model: &'a Model,
        /// K (4 values).
        gain: [f64; 4],
    },
    /// `−K (x − x_ref)` on the state, K the DMDc model's LQR gain (the floor).
    State {
        /// The model the reference rolls with.
        dmdc: &'a Dmdc,
        /// K (4 values).
        gain: Vec<f64>,
    },
}

/// The actuator's tracker: the reference of the plan being played.
#[derive(Debug, Clone)]
pub struct Tracker<'a> {
    law: TrackLaw<'a>,
    reference: Option<Vec<f64>>,
    last_planned: f64,
}

impl<'a> Tracker<'a> {
    /// A tracker that has received no plan yet (it corrects nothing until the first).
    pub fn new(law: TrackLaw<'a>) -> Self {
        Tracker { law, reference: None, last_planned: 0.0 }
    }

    /// Values the reference takes in a downlink packet.
    pub fn reference_len(&self) -> usize {
        match &self.law {
            TrackLaw::Latent { model, .. } | TrackLaw::Decoded { model, .. } => model.dims().d,
            TrackLaw::State { .. } => 4,
        }
    }

    /// This period's input: `planned` (what the buffer plays) corrected by the law, given the
    /// packet's reference when a packet arrived and the sensor's `measured` latent or state.
    pub fn apply(&mut self, reference: Option<&[f64]>, planned: f64, measured: &[f64]) -> Result<f64> {
        self.apply_held(reference, planned, measured, false)
    }

    /// [`Tracker::apply`]; with `hold` and no packet, the reference stays where it is instead
    /// of rolling on (the plan is spent and the tracker settles on its end).
    pub fn apply_held(
        &mut self,
        reference: Option<&[f64]>,
        planned: f64,
        measured: &[f64],
        hold: bool,
    ) -> Result<f64> {
        match reference {
            Some(r) => self.reference = Some(r.to_vec()),
            None if hold => {}
            None => {
                if let Some(r) = self.reference.take() {
                    self.reference = Some(self.advance(&r, self.last_planned)?);
                }
            }
        }
        self.last_planned = planned;
        let Some(r) = &self.reference else { return Ok(planned) };
        let correction = match &self.law {
            TrackLaw::Latent { gain, .. } | TrackLaw::State { gain, .. } => {
                gain.iter().zip(measured.iter().zip(r)).map(|(k, (m, r))| k * (m - r)).sum::<f64>()
            }
            TrackLaw::Decoded { model, gain } => {
                let (xm, xr) = (decode(model, measured)?, decode(model, r)?);
                (0..4).map(|i| gain[i] * (xm[i] - xr[i])).sum()
            }
        };
        Ok(planned - correction)
    }

    /// The correction's size `|K (m − m_ref)|` the law would apply now to `measured`, the
    /// reference rolled one period on under the last planned input; `None` before any plan.
    pub fn deviation(&self, measured: &[f64]) -> Result<Option<f64>> {
        let Some(r) = &self.reference else { return Ok(None) };
        let r = self.advance(r, self.last_planned)?;
        let c = match &self.law {
            TrackLaw::Latent { gain, .. } | TrackLaw::State { gain, .. } => {
                gain.iter().zip(measured.iter().zip(&r)).map(|(k, (m, r))| k * (m - r)).sum::<f64>()
            }
            TrackLaw::Decoded { model, gain } => {
                let (xm, xr) = (decode(model, measured)?, decode(model, &r)?);
                (0..4).map(|i| gain[i] * (xm[i] - xr[i])).sum()
            }
        };
        Ok(Some(c.abs()))
    }

    /// The reference one period on under the planned input.
    fn advance(&self, r: &[f64], u: f64) -> Result<Vec<f64>> {
        Ok(match &self.law {
            TrackLaw::Latent { model, .. } | TrackLaw::Decoded { model, .. } => {
                let z: Vec<f32> = r.iter().map(|&v| v as f32).collect();
                let mut next = vec![0f32; z.len()];
                model.predict(&z, &[u as f32], &mut next)?;
                next.iter().map(|&v| f64::from(v)).collect()
            }
            TrackLaw::State { dmdc, .. } => dmdc.predict(&[r[0], r[1], r[2], r[3]], &[u]).to_vec(),
        })
    }
}

fn decode(model: &Model, z: &[f64]) -> Result<[f64; 4]> {
    let z: Vec<f32> = z.iter().map(|&v| v as f32).collect();
    let mut x = [0f32; 4];
    model.decode(&z, &mut x)?;
    Ok(x.map(f64::from))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dmdc(a: [[f64; 4]; 4], b: [f64; 4]) -> Dmdc {
        Dmdc { a, b }
    }

    #[test]
    fn a_held_reference_stays_where_the_plan_left_it() {
        let mut a = [[0.0; 4]; 4];
        for (i, row) in a.iter_mut().enumerate() {
            row[i] = 1.1;
        }
        let m = dmdc(a, [1.0, 0.0, 0.0, 0.0]);
        let mut t = Tracker::new(TrackLaw::State { dmdc: &m, gain: vec![0.5, 0.0, 0.0, 0.0] });
        t.apply(Some(&[1.0, 0.0, 0.0, 0.0]), 0.0, &[1.0, 0.0, 0.0, 0.0]).unwrap();
        // Rolled on: 1.1 · 1 = 1.1; held: it stays at 1.0 and the law pulls towards it.
        let mut rolled = t.clone();
        let u = rolled.apply(None, 0.0, &[1.0, 0.0, 0.0, 0.0]).unwrap();
        assert!((u - 0.05).abs() < 1e-12, "{u}");
        let u = t.apply_held(None, 0.0, &[1.2, 0.0, 0.0, 0.0], true).unwrap();
        assert!((u + 0.1).abs() < 1e-12, "{u}");
        let u = t.apply_held(None, 0.0, &[1.2, 0.0, 0.0, 0.0], true).unwrap();
        assert!((u + 0.1).abs() < 1e-12, "the reference has not moved: {u}");
    }

    #[test]
    fn the_correction_is_the_law_on_the_deviation_from_the_rolled_reference() {
        // x' = A x + B u with A = 1.1 I, B = (1, 0, 0, 0); K = (0.5, 0, 0, 0).
        let mut a = [[0.0; 4]; 4];
        for (i, row) in a.iter_mut().enumerate() {
            row[i] = 1.1;
        }
        let m = dmdc(a, [1.0, 0.0, 0.0, 0.0]);
        let mut t = Tracker::new(TrackLaw::State { dmdc: &m, gain: vec![0.5, 0.0, 0.0, 0.0] });
        assert_eq!(t.reference_len(), 4);
        // Before any packet: the planned input as it is.
        assert_eq!(t.apply(None, 2.0, &[9.0, 0.0, 0.0, 0.0]).unwrap(), 2.0);
        // A packet with reference x_ref = (1, 0, 0, 0): u = 3 − 0.5 (1.4 − 1).
        let u = t.apply(Some(&[1.0, 0.0, 0.0, 0.0]), 3.0, &[1.4, 0.0, 0.0, 0.0]).unwrap();
        assert!((u - 2.8).abs() < 1e-12, "{u}");
        // Lost: the reference rolls with the planned 3.0: 1.1 · 1 + 3 = 4.1; u = 1 − 0.5 (4.0 − 4.1).
        let u = t.apply(None, 1.0, &[4.0, 0.0, 0.0, 0.0]).unwrap();
        assert!((u - 1.05).abs() < 1e-12, "{u}");
        // Lost again: 1.1 · 4.1 + 1.0 = 5.51.
        let u = t.apply(None, -1.0, &[5.51, 0.0, 0.0, 0.0]).unwrap();
        assert!((u + 1.0).abs() < 1e-12, "{u}");
    }
}
