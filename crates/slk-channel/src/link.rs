//! One plant's link: alternating uplink/downlink TDD slots, each with a fading draw and an
//! outage decision, payload quantisation and a ledger of everything sent.

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::fading::FadingProcess;
use crate::ledger::{Direction, Ledger};
use crate::params::LinkParams;

/// What happened in one slot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlotOutcome {
    /// Direction of the slot.
    pub direction: Direction,
    /// Sampling period the slot belongs to (0-based).
    pub period: u64,
    /// Power gain |H|² of the slot.
    pub gain: f64,
    /// Instantaneous SNR γ (linear).
    pub snr: f64,
    /// Capacity B log2(1 + γ) in bit/s.
    pub capacity_bps: f64,
    /// Whether the capacity met the target rate, so the packet got through.
    pub delivered: bool,
}

/// A seeded link. Time runs in slots: uplink then downlink in every sampling period; asking for
/// a direction out of turn lets the other slot pass unused (its draw is still consumed).
#[derive(Debug, Clone)]
pub struct Link {
    params: LinkParams,
    rng: rand_chacha::ChaCha8Rng,
    fading: FadingProcess,
    snr_per_gain: f64,
    next: Direction,
    period: u64,
    period_gain: Option<(u64, f64)>,
    ledger: Ledger,
}

impl Link {
    /// A link with validated `params`, its random stream seeded by `seed`.
    pub fn new(params: LinkParams, seed: u64) -> Result<Self> {
        Self::with_stream(params, seed, 0)
    }

    /// A link with validated `params` drawing from stream `stream` of the generator seeded by
    /// `seed` (so a run's links and its other random streams share one key and one layout).
    pub fn with_stream(params: LinkParams, seed: u64, stream: u64) -> Result<Self> {
        use rand::SeedableRng;
        params.validate()?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Ok(Link {
            params,
            rng,
            fading: FadingProcess::new(params.draw_correlation()),
            snr_per_gain: params.snr(1.0),
            next: Direction::Uplink,
            period: 0,
            period_gain: None,
            ledger: Ledger::default(),
        })
    }

    /// The link's parameters.
    pub fn params(&self) -> &LinkParams {
        &self.params
    }

    /// Everything sent so far.
    pub fn ledger(&self) -> &Ledger {
        &self.ledger
    }

    /// Takes the ledger, leaving an empty one.
    pub fn take_ledger(&mut self) -> Ledger {
        core::mem::take(&mut self.ledger)
    }

    /// Index of the sampling period the next slot belongs to.
    pub fn period(&self) -> u64 {
        self.period
    }

    /// Draws the next slot of `direction` and decides whether it is in outage; counts nothing.
    #[inline]
    pub fn next_slot(&mut self, direction: Direction) -> SlotOutcome {
        if direction != self.next {
            if !self.params.shared_draw {
                self.fading.next_gain(&mut self.rng);
            }
            self.advance();
        }
        let gain = if self.params.shared_draw {
            match self.period_gain {
                Some((p, g)) if p == self.period => g,
                _ => {
                    let g = self.fading.next_gain(&mut self.rng);
                    self.period_gain = Some((self.period, g));
                    g
                }
            }
        } else {
            self.fading.next_gain(&mut self.rng)
        };
        let snr = self.snr_per_gain * gain;
        let capacity_bps = self.params.capacity_bps(snr);
        let out = SlotOutcome {
            direction,
            period: self.period,
            gain,
            snr,
            capacity_bps,
            delivered: capacity_bps >= self.params.target_rate_bps,
        };
        self.advance();
        out
    }

    /// Sends `payload` in the next slot of `direction`: quantises it in place (what the receiver
    /// decodes if delivered), records the packet in the ledger and returns the slot's outcome.
    pub fn transmit(&mut self, direction: Direction, payload: &mut [f64]) -> SlotOutcome {
        let q = self.params.quantization;
        q.apply_all(payload);
        let out = self.next_slot(direction);
        let bits = u64::from(self.params.header_bits) + payload.len() as u64 * u64::from(q.bits_per_value());
        self.ledger.record(direction, payload.len(), bits, out.delivered);
        out
    }

    fn advance(&mut self) {
        self.next = match self.next {
            Direction::Uplink => Direction::Downlink,
            Direction::Downlink => {
                self.period += 1;
                Direction::Uplink
            }
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quantize::Quantization;

    #[test]
    fn slots_alternate_and_skips_keep_time() {
        let mut l = Link::new(LinkParams::default(), 1).unwrap();
        let a = l.next_slot(Direction::Uplink);
        let b = l.next_slot(Direction::Downlink);
        let c = l.next_slot(Direction::Downlink); // uplink of period 1 passes unused
        assert_eq!((a.period, b.period, c.period), (0, 0, 1));
        assert_eq!(l.period(), 2);
        // Slot k uses draw k whatever is skipped: compare with a link that used every slot.
        let mut full = Link::new(LinkParams::default(), 1).unwrap();
        let draws: Vec<f64> = (0..4)
            .map(|i| full.next_slot(if i % 2 == 0 { Direction::Uplink } else { Direction::Downlink }).gain)
            .collect();
        assert_eq!([a.gain, b.gain, c.gain], [draws[0], draws[1], draws[3]]);
    }

    #[test]
    fn shared_draw_loses_both_slots_together() {
        let p = LinkParams { shared_draw: true, mean_snr_db: 5.0, ..Default::default() };
        let mut l = Link::new(p, 9).unwrap();
        for _ in 0..1000 {
            let u = l.next_slot(Direction::Uplink);
            let d = l.next_slot(Direction::Downlink);
            assert_eq!(u.gain, d.gain);
            assert_eq!(u.delivered, d.delivered);
        }
    }

    #[test]
    fn ledger_counts_bits_with_header_and_quantisation() {
        let p = LinkParams { quantization: Quantization::F16, header_bits: 24, ..Default::default() };
        let mut l = Link::new(p, 2).unwrap();
        let mut delivered = 0;
        for _ in 0..100 {
            let mut z = [0.1, 0.2];
            delivered += u64::from(l.transmit(Direction::Uplink, &mut z).delivered);
            assert_eq!(z[0], 0.0999755859375);
            let mut u = [3.0];
            l.transmit(Direction::Downlink, &mut u);
        }
        let up = l.ledger().uplink;
        assert_eq!(up.packets_attempted, 100);
        assert_eq!(up.packets_delivered, delivered);
        assert_eq!(up.values_attempted, 200);
        assert_eq!(up.bits_attempted, 100 * (24 + 2 * 16));
        assert_eq!(up.bits_delivered, delivered * (24 + 2 * 16));
        assert_eq!(l.ledger().downlink.values_attempted, 100);
        let taken = l.take_ledger();
        assert_eq!(taken.uplink, up);
        assert_eq!(l.ledger().uplink.packets_attempted, 0);
    }

    #[test]
    fn invalid_params_are_errors() {
        let p = LinkParams { bandwidth_hz: -1.0, ..Default::default() };
        assert!(Link::new(p, 0).is_err());
    }
}
