//! Loss statistics of a packet sequence, with its two-state (Gilbert–Elliott) Markov fit.

use serde::{Deserialize, Serialize};

/// Loss rate, burst lengths and the fitted good↔bad transition probabilities.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossStats {
    /// Number of packets seen.
    pub packets: u64,
    /// Share lost.
    pub loss_rate: f64,
    /// Mean length of a run of consecutive losses (0 if none).
    pub mean_burst: f64,
    /// Estimated P(lost next | delivered now).
    pub p_good_to_bad: f64,
    /// Estimated P(delivered next | lost now).
    pub p_bad_to_good: f64,
}

impl LossStats {
    /// Statistics of a sequence of delivery outcomes (`true` = delivered).
    pub fn from_outcomes(delivered: impl IntoIterator<Item = bool>) -> Self {
        let (mut n, mut lost, mut bursts) = (0u64, 0u64, 0u64);
        let (mut from_good, mut good_to_bad, mut from_bad, mut bad_to_good) = (0u64, 0u64, 0u64, 0u64);
        let mut prev: Option<bool> = None;
        for ok in delivered {
            n += 1;
            if !ok {
                lost += 1;
            }
            match prev {
                Some(true) => {
                    from_good += 1;
                    good_to_bad += u64::from(!ok);
                }
                Some(false) => {
                    from_bad += 1;
                    bad_to_good += u64::from(ok);
                }
                None => {}
            }
            if !ok && prev != Some(false) {
                bursts += 1;
            }
            prev = Some(ok);
        }
        let ratio = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        LossStats {
            packets: n,
            loss_rate: ratio(lost, n),
            mean_burst: ratio(lost, bursts),
            p_good_to_bad: ratio(good_to_bad, from_good),
            p_bad_to_good: ratio(bad_to_good, from_bad),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bursts_and_transitions() {
        // D L L D L D D L L L
        let seq = [true, false, false, true, false, true, true, false, false, false];
        let s = LossStats::from_outcomes(seq);
        assert_eq!(s.packets, 10);
        assert_eq!(s.loss_rate, 0.6);
        assert_eq!(s.mean_burst, 2.0);
        // From good (indices 0, 3, 5, 6): next lost at 1, 4, 7 → 3 of 4.
        assert_eq!(s.p_good_to_bad, 0.75);
        // From bad (1, 2, 4, 7, 8; 9 is last): next delivered at 3, 5 → 2 of 5.
        assert_eq!(s.p_bad_to_good, 0.4);
        let empty = LossStats::from_outcomes([]);
        assert_eq!(empty.mean_burst, 0.0);
    }
}
