//! Link parameters with the paper's defaults (docs/link.md), and the quantities derived from them.

use serde::{Deserialize, Serialize};

use crate::bessel::j0;
use crate::error::{Error, Result, check, positive};
use crate::quantize::Quantization;

/// How the channel gain H evolves from slot to slot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Fading {
    /// Independent block Rayleigh fading: a fresh H ~ CN(0, 1) every slot (the paper; default).
    #[default]
    Iid,
    /// First-order Gauss–Markov `H' = ρ H + √(1−ρ²) W`, with the one-slot coefficient ρ given.
    GaussMarkov {
        /// Correlation of H between consecutive slots, in [−1, 1].
        rho: f64,
    },
    /// Gauss–Markov with Jakes' coefficient `ρ = J0(2π f_D Δt)` from a Doppler spread.
    Doppler {
        /// Maximum Doppler frequency f_D (Hz), >= 0.
        doppler_hz: f64,
    },
}

/// Parameters of one plant's wireless link; every field defaults to the paper's value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkParams {
    /// Mean received SNR γ̄ in dB (default 15; the paper uses 5 and 15).
    pub mean_snr_db: f64,
    /// Bandwidth B in Hz (default 20 MHz).
    pub bandwidth_hz: f64,
    /// Target rate R̄ in bit/s: a slot whose capacity is below it is lost (default 20 Mbit/s).
    pub target_rate_bps: f64,
    /// Path-loss exponent η (default 3).
    pub path_loss_exponent: f64,
    /// Transmit power P in W, the same both ways (default 0.1).
    pub tx_power_w: f64,
    /// Transmitter–receiver distance D in m (default 50).
    pub distance_m: f64,
    /// Reference distance D0 in m (default 1).
    pub ref_distance_m: f64,
    /// Path loss at the reference distance PL(D0) in dB (default 40).
    pub ref_path_loss_db: f64,
    /// Sampling period τ in s: one uplink and one downlink slot each (default 0.1).
    pub sampling_period_s: f64,
    /// Fading process (default i.i.d. per slot).
    pub fading: Fading,
    /// One fading draw for both slots of a period, so they are lost together (default false).
    pub shared_draw: bool,
    /// How each payload value is coded (default 32-bit float).
    pub quantization: Quantization,
    /// Header bits added to every packet (default 0: the paper counts values only).
    pub header_bits: u32,
}

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams {
            mean_snr_db: 15.0,
            bandwidth_hz: 20e6,
            target_rate_bps: 20e6,
            path_loss_exponent: 3.0,
            tx_power_w: 0.1,
            distance_m: 50.0,
            ref_distance_m: 1.0,
            ref_path_loss_db: 40.0,
            sampling_period_s: 0.1,
            fading: Fading::Iid,
            shared_draw: false,
            quantization: Quantization::F32,
            header_bits: 0,
        }
    }
}

impl LinkParams {
    /// The defaults at another mean SNR (dB).
    pub fn with_snr_db(mean_snr_db: f64) -> Self {
        LinkParams { mean_snr_db, ..Self::default() }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        check(
            "mean_snr_db",
            self.mean_snr_db,
            (-100.0..=200.0).contains(&self.mean_snr_db),
            "must be in [-100, 200] dB",
        )?;
        positive("bandwidth_hz", self.bandwidth_hz)?;
        positive("target_rate_bps", self.target_rate_bps)?;
        check("path_loss_exponent", self.path_loss_exponent, self.path_loss_exponent >= 0.0, "must be >= 0")?;
        positive("tx_power_w", self.tx_power_w)?;
        positive("distance_m", self.distance_m)?;
        positive("ref_distance_m", self.ref_distance_m)?;
        check("ref_path_loss_db", self.ref_path_loss_db, true, "must be finite")?;
        positive("sampling_period_s", self.sampling_period_s)?;
        match self.fading {
            Fading::Iid => {}
            Fading::GaussMarkov { rho } => {
                check("fading.rho", rho, (-1.0..=1.0).contains(&rho), "must be in [-1, 1]")?;
            }
            Fading::Doppler { doppler_hz } => {
                check("fading.doppler_hz", doppler_hz, doppler_hz >= 0.0, "must be >= 0")?;
            }
        }
        self.quantization.validate()?;
        if self.header_bits > 1 << 20 {
            return Err(Error::InvalidParam {
                field: "header_bits",
                value: f64::from(self.header_bits),
                reason: "must be <= 2^20",
            });
        }
        Ok(())
    }

    /// Mean SNR γ̄ as a linear ratio.
    pub fn mean_snr(&self) -> f64 {
        10f64.powf(self.mean_snr_db / 10.0)
    }

    /// Path loss `PL(D) = PL(D0) + 10 η log10(D / D0)` in dB at distance `d` m.
    pub fn path_loss_db(&self, d: f64) -> f64 {
        self.ref_path_loss_db + 10.0 * self.path_loss_exponent * (d / self.ref_distance_m).log10()
    }

    /// Noise power N_c (W) that gives the mean SNR at the link's distance with E|H|² = 1.
    pub fn noise_power_w(&self) -> f64 {
        self.tx_power_w * 10f64.powf(-self.path_loss_db(self.distance_m) / 10.0) / self.mean_snr()
    }

    /// Instantaneous SNR `γ = 10^(−PL(D0)/10) P |H|² / N_c (D0/D)^η` for a power gain `|H|²`.
    pub fn snr(&self, gain: f64) -> f64 {
        10f64.powf(-self.ref_path_loss_db / 10.0)
            * self.tx_power_w
            * gain
            * (self.ref_distance_m / self.distance_m).powf(self.path_loss_exponent)
            / self.noise_power_w()
    }

    /// Shannon capacity `B log2(1 + γ)` in bit/s.
    pub fn capacity_bps(&self, snr: f64) -> f64 {
        self.bandwidth_hz * snr.ln_1p() / core::f64::consts::LN_2
    }

    /// Time between two consecutive fading draws: half a period, or a whole one with a shared draw.
    pub fn draw_spacing_s(&self) -> f64 {
        if self.shared_draw { self.sampling_period_s } else { 0.5 * self.sampling_period_s }
    }

    /// Correlation ρ of H between consecutive draws (0 for i.i.d. fading).
    pub fn draw_correlation(&self) -> f64 {
        match self.fading {
            Fading::Iid => 0.0,
            Fading::GaussMarkov { rho } => rho,
            Fading::Doppler { doppler_hz } => {
                j0(2.0 * core::f64::consts::PI * doppler_hz * self.draw_spacing_s())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snr_is_mean_snr_times_gain() {
        let p = LinkParams::default();
        p.validate().unwrap();
        assert!((p.path_loss_db(50.0) - (40.0 + 30.0 * 50f64.log10())).abs() < 1e-12);
        assert!((p.snr(1.0) / p.mean_snr() - 1.0).abs() < 1e-12);
        assert!((p.snr(0.25) / p.mean_snr() - 0.25).abs() < 1e-12);
        assert!((p.capacity_bps(1.0) - 20e6).abs() < 1e-6);
        // Moving farther away at fixed noise lowers the SNR by the path-loss slope.
        let far = LinkParams { distance_m: 100.0, ..p };
        let ratio_db =
            10.0 * (p.noise_power_w() * p.mean_snr() / (far.noise_power_w() * far.mean_snr())).log10();
        assert!((ratio_db - 30.0 * 2f64.log10()).abs() < 1e-9);
    }

    #[test]
    fn validation_names_fields() {
        let p = LinkParams::default();
        let cases: [(LinkParams, &str); 5] = [
            (LinkParams { bandwidth_hz: 0.0, ..p }, "bandwidth_hz"),
            (LinkParams { mean_snr_db: f64::NAN, ..p }, "mean_snr_db"),
            (LinkParams { distance_m: -1.0, ..p }, "distance_m"),
            (LinkParams { fading: Fading::GaussMarkov { rho: 1.5 }, ..p }, "fading.rho"),
            (LinkParams { fading: Fading::Doppler { doppler_hz: -2.0 }, ..p }, "fading.doppler_hz"),
        ];
        for (bad, field) in cases {
            match bad.validate() {
                Err(Error::InvalidParam { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }

    #[test]
    fn doppler_correlation_and_json() {
        let p = LinkParams { fading: Fading::Doppler { doppler_hz: 0.0 }, ..Default::default() };
        assert_eq!(p.draw_correlation(), 1.0);
        let p = LinkParams { fading: Fading::Doppler { doppler_hz: 1.0 }, ..Default::default() };
        assert!((p.draw_correlation() - j0(2.0 * core::f64::consts::PI * 0.05)).abs() < 1e-15);
        let text = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<LinkParams>(&text).unwrap(), p);
        let q: LinkParams =
            serde_json::from_str(r#"{"mean_snr_db": 5, "fading": {"kind": "gauss-markov", "rho": 0.9}}"#)
                .unwrap();
        assert_eq!(q.fading, Fading::GaussMarkov { rho: 0.9 });
        assert!(serde_json::from_str::<LinkParams>(r#"{"snr": 5}"#).is_err());
    }
}
