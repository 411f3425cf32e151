//! slk-channel through its public API: Monte Carlo against the closed form, correlation, seeds.

use slk_channel::{Direction, Fading, Link, LinkParams, LossStats, Outage};

/// Delivery outcomes of `n` uplink slots (downlinks used too, so time runs as in a loop).
fn uplink_outcomes(params: LinkParams, seed: u64, n: usize) -> Vec<bool> {
    let mut link = Link::new(params, seed).unwrap();
    (0..n)
        .map(|_| {
            let up = link.next_slot(Direction::Uplink).delivered;
            link.next_slot(Direction::Downlink);
            up
        })
        .collect()
}

/// Mean loss and its standard error by batch means (valid for correlated sequences too).
fn loss_rate_with_se(outcomes: &[bool], batches: usize) -> (f64, f64) {
    let size = outcomes.len() / batches;
    let rates: Vec<f64> =
        outcomes.chunks_exact(size).map(|c| c.iter().filter(|d| !**d).count() as f64 / size as f64).collect();
    let mean = rates.iter().sum::<f64>() / rates.len() as f64;
    let var = rates.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (rates.len() - 1) as f64;
    (mean, (var / rates.len() as f64).sqrt())
}

#[test]
fn monte_carlo_outage_matches_the_closed_form() {
    for (snr, paper) in [(5.0, 0.271), (15.0, 0.031)] {
        let params = LinkParams::with_snr_db(snr);
        let closed = Outage::of(&params).probability;
        assert!((closed - paper).abs() < 5e-4, "{snr} dB: closed form {closed}");
        let n = 400_000;
        let lost = uplink_outcomes(params, 17, n).iter().filter(|d| !**d).count() as f64 / n as f64;
        let se = (closed * (1.0 - closed) / n as f64).sqrt();
        assert!((lost - closed).abs() < 3.0 * se, "{snr} dB: MC {lost} vs {closed} (se {se})");
    }
}

#[test]
fn correlated_fading_keeps_the_loss_rate_and_lengthens_bursts() {
    let iid = LinkParams::with_snr_db(5.0);
    let closed = Outage::of(&iid).probability;
    let n = 400_000;
    let a = uplink_outcomes(iid, 3, n);
    for fading in [Fading::GaussMarkov { rho: 0.95 }, Fading::Doppler { doppler_hz: 0.5 }] {
        let corr = LinkParams { fading, ..iid };
        let b = uplink_outcomes(corr, 3, n);
        let (rate, se) = loss_rate_with_se(&b, 100);
        assert!((rate - closed).abs() < 3.0 * se.max(1e-4), "{fading:?}: {rate} vs {closed} (se {se})");
        let (sa, sb) =
            (LossStats::from_outcomes(a.iter().copied()), LossStats::from_outcomes(b.iter().copied()));
        assert!(
            sb.mean_burst > 1.5 * sa.mean_burst,
            "{fading:?}: bursts {} vs i.i.d. {}",
            sb.mean_burst,
            sa.mean_burst
        );
        // The two-state fit says the same thing: leaving a loss burst is rarer.
        assert!(sb.p_bad_to_good < sa.p_bad_to_good);
    }
    // i.i.d. bursts are geometric: mean 1 / (1 − ε).
    let s = LossStats::from_outcomes(a.iter().copied());
    assert!((s.mean_burst - 1.0 / (1.0 - closed)).abs() < 0.02, "{}", s.mean_burst);
}

#[test]
fn same_seed_same_bits() {
    let p = LinkParams { fading: Fading::Doppler { doppler_hz: 2.0 }, ..LinkParams::with_snr_db(5.0) };
    let run = |seed| {
        let mut l = Link::new(p, seed).unwrap();
        (0..1000)
            .map(|i| {
                l.next_slot(if i % 2 == 0 { Direction::Uplink } else { Direction::Downlink }).gain.to_bits()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(8), run(8));
    assert_ne!(run(8), run(9));
}

#[test]
fn invalid_link_parameters_are_errors() {
    let bad = [
        LinkParams { mean_snr_db: f64::INFINITY, ..Default::default() },
        LinkParams { target_rate_bps: 0.0, ..Default::default() },
        LinkParams { fading: Fading::GaussMarkov { rho: f64::NAN }, ..Default::default() },
    ];
    for p in bad {
        let e = Link::new(p, 0).unwrap_err();
        assert!(e.to_string().contains("invalid link parameter"), "{e}");
    }
}
