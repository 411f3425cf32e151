//! Closed-form outage of a Rayleigh block-fading link (the paper's eq. (6)).

use serde::{Deserialize, Serialize};

use crate::params::LinkParams;

/// The outage of a link: its probability and the fading gain below which a slot is lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Outage {
    /// Loss probability `ε = 1 − exp(−(2^(R̄/B) − 1) / γ̄)`.
    pub probability: f64,
    /// Power gain |H|² below which capacity falls short of the target rate.
    pub gain_threshold: f64,
}

impl Outage {
    /// The closed-form outage of `params` (|H|² ~ Exp(1)).
    pub fn of(params: &LinkParams) -> Self {
        let spectral = params.target_rate_bps / params.bandwidth_hz;
        let gain_threshold = (spectral * core::f64::consts::LN_2).exp_m1() / params.mean_snr();
        Outage { probability: -(-gain_threshold).exp_m1(), gain_threshold }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_values() {
        let hi = Outage::of(&LinkParams::with_snr_db(15.0));
        let lo = Outage::of(&LinkParams::with_snr_db(5.0));
        assert!((hi.probability - 0.031).abs() < 0.0005, "{}", hi.probability);
        assert!((lo.probability - 0.271).abs() < 0.0005, "{}", lo.probability);
        // At the threshold gain the capacity equals the target rate.
        let p = LinkParams::default();
        assert!((p.capacity_bps(p.snr(hi.gain_threshold)) - p.target_rate_bps).abs() < 1e-3);
    }
}
