//! One cell shared by many plants (docs/fleet.md): a base station, N plants at their own
//! distances, and per sampling period an uplink and a downlink frame of S resource slots.
//!
//! A slot of bandwidth B_s and duration T_s carries `B_s T_s log2(1 + γ)` bits at the
//! instantaneous SNR γ of the plant it is granted to; γ = γ̄_i |H|² with |H|² ~ Exp(1) drawn
//! afresh for every plant, slot and frame (Rayleigh fading, i.i.d.), and γ̄_i the plant's mean
//! SNR from the path-loss model, `γ̄_i = γ̄ (D / D_i)^η` (one noise power for the cell; γ̄ is the
//! mean SNR at the cell's reference distance D). A packet of b bits granted k slots arrives when
//! the k slots together carry at least b bits. The scheduler grants slots without knowing the
//! fading: it gives each packet the fewest slots whose outage probability at its plant's mean
//! SNR is at most the cell's target (estimated once per plant and packet size on a fixed set of
//! draws).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check, positive};
use crate::ledger::Direction;

/// Parameters of a shared cell; every field has a documented default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CellParams {
    /// Resource slots in each uplink and each downlink frame, one frame of each per sampling
    /// period (default 64).
    pub slots: usize,
    /// Bandwidth of one slot, Hz (default 60 kHz).
    pub slot_bandwidth_hz: f64,
    /// Duration of one slot, s (default 1/15 ms: with 60 kHz, 4 channel uses a slot).
    pub slot_duration_s: f64,
    /// Mean SNR at the reference distance, dB (default 15, the paper's).
    pub mean_snr_db: f64,
    /// Reference distance of `mean_snr_db`, m (default 50, the paper's).
    pub reference_distance_m: f64,
    /// Path-loss exponent η (default 3, the paper's).
    pub path_loss_exponent: f64,
    /// Outage probability the scheduler plans each packet's slots for (default 0.05).
    pub target_outage: f64,
    /// Header bits of every packet (default 0: the paper counts values only).
    pub header_bits: u32,
}

impl Default for CellParams {
    fn default() -> Self {
        CellParams {
            slots: 64,
            slot_bandwidth_hz: 60e3,
            slot_duration_s: 1.0 / 15e3,
            mean_snr_db: 15.0,
            reference_distance_m: 50.0,
            path_loss_exponent: 3.0,
            target_outage: 0.05,
            header_bits: 0,
        }
    }
}

impl CellParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        if !(1..=1_000_000).contains(&self.slots) {
            return Err(Error::InvalidParam {
                field: "cell.slots",
                value: self.slots as f64,
                reason: "must be in 1..=1000000",
            });
        }
        positive("cell.slot_bandwidth_hz", self.slot_bandwidth_hz)?;
        positive("cell.slot_duration_s", self.slot_duration_s)?;
        check(
            "cell.slot_bandwidth_hz",
            self.slot_bandwidth_hz,
            (self.slot_bandwidth_hz * self.slot_duration_s) < 1e12,
            "bandwidth × duration must be < 1e12 channel uses",
        )?;
        check(
            "cell.mean_snr_db",
            self.mean_snr_db,
            (-100.0..=200.0).contains(&self.mean_snr_db),
            "must be in [-100, 200] dB",
        )?;
        positive("cell.reference_distance_m", self.reference_distance_m)?;
        check(
            "cell.path_loss_exponent",
            self.path_loss_exponent,
            (0.0..=10.0).contains(&self.path_loss_exponent),
            "must be in [0, 10]",
        )?;
        check(
            "cell.target_outage",
            self.target_outage,
            (0.001..=0.5).contains(&self.target_outage),
            "must be in [0.001, 0.5]",
        )?;
        if self.header_bits > 1 << 20 {
            return Err(Error::InvalidParam {
                field: "cell.header_bits",
                value: f64::from(self.header_bits),
                reason: "must be <= 2^20",
            });
        }
        Ok(())
    }

    /// Mean SNR (linear) of a plant at `distance_m`.
    pub fn mean_snr_at(&self, distance_m: f64) -> f64 {
        10f64.powf(self.mean_snr_db / 10.0)
            * (self.reference_distance_m / distance_m).powf(self.path_loss_exponent)
    }

    /// Channel uses of one slot, `B_s T_s`.
    pub fn channel_uses(&self) -> f64 {
        self.slot_bandwidth_hz * self.slot_duration_s
    }
}

/// Slots granted to one plant in one frame, for a packet of `bits`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Grant {
    /// The plant (its index in the cell).
    pub plant: usize,
    /// Slots granted.
    pub slots: usize,
    /// Bits of the packet.
    pub bits: u64,
}

/// A seeded shared cell: its plants' mean SNRs and the fading of every slot.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    params: CellParams,
    mean_snr: Vec<f64>,
    /// Slots planned per (plant, packet bits), computed on first use.
    planned: std::collections::HashMap<(usize, u64), usize>,
    seed: u64,
    frame: u64,
}

impl Cell {
    /// A cell of validated `params` with one plant at each of `distances_m`, its fading drawn
    /// from `seed`.
    pub fn new(params: CellParams, distances_m: &[f64], seed: u64) -> Result<Cell> {
        params.validate()?;
        for &d in distances_m {
            positive("distance_m", d)?;
        }
        let mean_snr: Vec<f64> = distances_m.iter().map(|&d| params.mean_snr_at(d)).collect();
        Ok(Cell { params, mean_snr, planned: std::collections::HashMap::new(), seed, frame: 0 })
    }

    /// The cell's parameters.
    pub fn params(&self) -> &CellParams {
        &self.params
    }

    /// Plants in the cell.
    pub fn plants(&self) -> usize {
        self.mean_snr.len()
    }

    /// Mean SNR of `plant` in dB.
    pub fn mean_snr_db(&self, plant: usize) -> f64 {
        10.0 * self.mean_snr[plant].log10()
    }

    /// Slots the scheduler plans for a packet of `bits` to `plant`: the fewest whose outage
    /// probability at its mean SNR is at most the target; more than the frame holds when even
    /// the whole frame is not enough.
    pub fn slots_for(&mut self, plant: usize, bits: u64) -> usize {
        if let Some(&k) = self.planned.get(&(plant, bits)) {
            return k;
        }
        let k = plan_slots(&self.params, self.mean_snr[plant], bits);
        self.planned.insert((plant, bits), k);
        k
    }

    /// Runs the next frame of `direction` (frames alternate uplink, downlink, one pair per
    /// period; asking out of turn lets the other frame pass empty) with the `grants` laid out
    /// in order; `delivered[g]` tells whether grant g's packet arrived. Grants beyond the
    /// frame's slots are not served (not delivered).
    pub fn frame(&mut self, direction: Direction, grants: &[Grant], delivered: &mut Vec<bool>) {
        let want = match direction {
            Direction::Uplink => 0,
            Direction::Downlink => 1,
        };
        if self.frame % 2 != want {
            self.frame += 1;
        }
        let cu = self.params.channel_uses();
        delivered.clear();
        let mut first = 0usize;
        for g in grants {
            let end = first.saturating_add(g.slots);
            if g.slots == 0 || end > self.params.slots {
                delivered.push(false);
                continue;
            }
            let snr = self.mean_snr[g.plant];
            let carried: f64 = (first..end).map(|s| cu * (snr * self.gain(g.plant, s)).log2_1p()).sum();
            delivered.push(carried >= g.bits as f64);
            first = end;
        }
        self.frame += 1;
    }

    /// |H|² ~ Exp(1) of the `slot`-th slot granted to `plant` in the current frame: a
    /// counter-based draw, so a plant's fading does not depend on where in the frame the
    /// scheduler put it or whom else it served (slots are exchangeable under i.i.d. fading, and
    /// schedulers are compared on common draws).
    fn gain(&self, plant: usize, slot: usize) -> f64 {
        let key = mix(mix(mix(self.seed ^ 0x9e37_79b9_7f4a_7c15) ^ plant as u64) ^ self.frame) ^ slot as u64;
        let u = (mix(key) >> 11) as f64 * (1.0 / (1u64 << 53) as f64); // [0, 1)
        -(-u).ln_1p()
    }
}

/// Draws of the outage estimate: enough that a 5 % target is estimated within about ±0.5 %.
const OUTAGE_DRAWS: usize = 2000;

/// Key of the outage estimate's draws (apart from every cell's own).
const OUTAGE_KEY: u64 = 0x6f75_7461_6765;

/// The fewest slots (up to the frame's) for `bits` at mean SNR `snr` whose outage, estimated on
/// a fixed set of exponential draws, is at most the target; the frame's slots plus one when
/// none is.
fn plan_slots(p: &CellParams, snr: f64, bits: u64) -> usize {
    let cu = p.channel_uses();
    let need = bits as f64;
    // Fewer slots than the mean capacity needs cannot do: start there.
    let mean_bits = cu * snr.log2_1p();
    let start = if mean_bits > 0.0 { ((need / mean_bits).floor() as usize).max(1) } else { p.slots + 1 };
    let allowed = (p.target_outage * OUTAGE_DRAWS as f64).floor() as usize;
    let mut carried = vec![0.0f64; OUTAGE_DRAWS];
    let draw = |t: usize, j: usize| {
        let u = (mix(mix(OUTAGE_KEY ^ t as u64) ^ j as u64) >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        -(-u).ln_1p()
    };
    let mut k = 0usize;
    while k < start.min(p.slots + 1) {
        for (t, c) in carried.iter_mut().enumerate() {
            *c += cu * (snr * draw(t, k)).log2_1p();
        }
        k += 1;
    }
    while k <= p.slots {
        let lost = carried.iter().filter(|&&c| c < need).count();
        if k > 0 && lost <= allowed {
            return k;
        }
        for (t, c) in carried.iter_mut().enumerate() {
            *c += cu * (snr * draw(t, k)).log2_1p();
        }
        k += 1;
    }
    p.slots + 1
}

/// `log2(1 + x)`.
trait Log2OnePlus {
    fn log2_1p(self) -> f64;
}

impl Log2OnePlus for f64 {
    #[inline]
    fn log2_1p(self) -> f64 {
        self.ln_1p() / core::f64::consts::LN_2
    }
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_snr_follows_the_path_loss() {
        let p = CellParams::default();
        assert!((10.0 * p.mean_snr_at(50.0).log10() - 15.0).abs() < 1e-12);
        // Twice as far: 10 η log10 2 = 9.03 dB less.
        assert!((10.0 * p.mean_snr_at(100.0).log10() - (15.0 - 30.0 * 2f64.log10())).abs() < 1e-9);
    }

    #[test]
    fn slots_scale_with_bits_and_the_frame_serves_in_order() {
        let mut cell = Cell::new(CellParams::default(), &[50.0, 50.0, 200.0], 1).unwrap();
        // At 15 dB a slot of 4 channel uses carries 4 log2(1 + 31.6) = 20.1 bits on average;
        // Rayleigh fading asks for more slots than that for a 5 % outage.
        let (k64, k128) = (cell.slots_for(0, 64), cell.slots_for(0, 128));
        assert!((5..=8).contains(&k64), "{k64}");
        assert!(k128 > k64 && k128 <= 2 * k64, "{k64} {k128}");
        assert!(cell.slots_for(2, 64) > k64);
        // The planned outage holds on the cell's own draws.
        let mut lost = 0;
        let mut d = Vec::new();
        let g = [Grant { plant: 0, slots: k64, bits: 64 }];
        for _ in 0..4000 {
            cell.frame(Direction::Uplink, &g, &mut d);
            lost += usize::from(!d[0]);
        }
        assert!((50..=280).contains(&lost), "{lost} of 4000 lost");
        let mut cell = Cell::new(CellParams { slots: 10, ..Default::default() }, &[50.0, 50.0], 1).unwrap();
        let grants = [Grant { plant: 0, slots: 8, bits: 64 }, Grant { plant: 1, slots: 4, bits: 64 }];
        let mut d = Vec::new();
        cell.frame(Direction::Uplink, &grants, &mut d);
        // The second grant does not fit in the frame.
        assert!(!d[1]);
        // Eight slots at the planned rate carry twice the bits: lost only in a deep fade.
        let mut lost = 0;
        for _ in 0..1000 {
            cell.frame(Direction::Uplink, &grants[..1], &mut d);
            lost += usize::from(!d[0]);
        }
        assert!(lost < 20, "{lost}");
    }

    #[test]
    fn fading_is_exponential_and_the_same_whatever_the_schedule() {
        let cell = Cell::new(CellParams::default(), &[50.0; 4], 7).unwrap();
        let n = 20_000;
        let mean: f64 = (0..n).map(|s| cell.gain(1, s)).sum::<f64>() / n as f64;
        assert!((mean - 1.0).abs() < 0.03, "{mean}");
        let below = (0..n).filter(|&s| cell.gain(2, s) < 0.1).count() as f64 / n as f64;
        assert!((below - (1.0 - (-0.1f64).exp())).abs() < 0.01, "{below}");
        assert_ne!(cell.gain(0, 0), cell.gain(1, 0));
        // A plant's draws do not depend on which other plants were served.
        let (mut a, mut b) = (cell.clone(), cell.clone());
        let mut d = Vec::new();
        a.frame(Direction::Uplink, &[Grant { plant: 3, slots: 2, bits: 1 }], &mut d);
        b.frame(Direction::Uplink, &[], &mut d);
        assert_eq!(a.frame, b.frame);
        assert_eq!(a.gain(3, 5), b.gain(3, 5));
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let e = Cell::new(CellParams { slots: 0, ..Default::default() }, &[50.0], 0).unwrap_err();
        assert!(e.to_string().contains("cell.slots"));
        let e = Cell::new(CellParams::default(), &[-1.0], 0).unwrap_err();
        assert!(e.to_string().contains("distance_m"));
        let e =
            Cell::new(CellParams { target_outage: f64::NAN, ..Default::default() }, &[1.0], 0).unwrap_err();
        assert!(e.to_string().contains("target_outage"));
    }
}
