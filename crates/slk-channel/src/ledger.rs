//! Communication accounting: every transmission counted, per direction.

use core::ops::AddAssign;

use serde::{Deserialize, Serialize};

/// Which way a packet goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Sensor → controller (states or latents).
    Uplink,
    /// Controller → actuator (commands).
    Downlink,
}

/// Counts of one direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Counts {
    /// Packets sent.
    pub packets_attempted: u64,
    /// Packets received.
    pub packets_delivered: u64,
    /// Scalar values sent.
    pub values_attempted: u64,
    /// Scalar values received.
    pub values_delivered: u64,
    /// Bits sent (payload and header).
    pub bits_attempted: u64,
    /// Bits received.
    pub bits_delivered: u64,
}

impl Counts {
    /// Share of packets lost (0 when nothing was sent).
    pub fn loss_rate(&self) -> f64 {
        if self.packets_attempted == 0 {
            0.0
        } else {
            1.0 - self.packets_delivered as f64 / self.packets_attempted as f64
        }
    }
}

impl AddAssign for Counts {
    fn add_assign(&mut self, o: Counts) {
        self.packets_attempted += o.packets_attempted;
        self.packets_delivered += o.packets_delivered;
        self.values_attempted += o.values_attempted;
        self.values_delivered += o.values_delivered;
        self.bits_attempted += o.bits_attempted;
        self.bits_delivered += o.bits_delivered;
    }
}

/// Packets, values and bits attempted and delivered in each direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Ledger {
    /// Sensor → controller.
    pub uplink: Counts,
    /// Controller → actuator.
    pub downlink: Counts,
}

impl Ledger {
    /// Records one packet of `values` values and `bits` bits.
    pub fn record(&mut self, direction: Direction, values: usize, bits: u64, delivered: bool) {
        let c = self.counts_mut(direction);
        let values = values as u64;
        c.packets_attempted += 1;
        c.values_attempted += values;
        c.bits_attempted += bits;
        if delivered {
            c.packets_delivered += 1;
            c.values_delivered += values;
            c.bits_delivered += bits;
        }
    }

    /// The counts of one direction.
    pub fn counts(&self, direction: Direction) -> &Counts {
        match direction {
            Direction::Uplink => &self.uplink,
            Direction::Downlink => &self.downlink,
        }
    }

    fn counts_mut(&mut self, direction: Direction) -> &mut Counts {
        match direction {
            Direction::Uplink => &mut self.uplink,
            Direction::Downlink => &mut self.downlink,
        }
    }
}

impl AddAssign for Ledger {
    fn add_assign(&mut self, o: Ledger) {
        self.uplink += o.uplink;
        self.downlink += o.downlink;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_add_up() {
        let mut l = Ledger::default();
        l.record(Direction::Uplink, 4, 128, true);
        l.record(Direction::Uplink, 4, 128, false);
        l.record(Direction::Downlink, 1, 40, true);
        assert_eq!(l.uplink.packets_attempted, 2);
        assert_eq!(l.uplink.packets_delivered, 1);
        assert_eq!(l.uplink.values_attempted, 8);
        assert_eq!(l.uplink.bits_delivered, 128);
        assert_eq!(l.uplink.loss_rate(), 0.5);
        assert_eq!(l.counts(Direction::Downlink).bits_attempted, 40);
        let mut total = l;
        total += l;
        assert_eq!(total.uplink.values_delivered, 8);
        assert_eq!(Counts::default().loss_rate(), 0.0);
    }
}
