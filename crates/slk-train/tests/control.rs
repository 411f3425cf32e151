//! Closed loop over the link: the floor controls, the accounting adds up, losses show.

use slk_channel::LinkParams;
use slk_sim::{Dataset, DatasetConfig, Scenario};
use slk_train::eval::{ControlConfig, ControllerKind, Dmdc, run_control};
use slk_train::train::{DskConfig, train_dsk};

fn perfect() -> LinkParams {
    LinkParams::with_snr_db(150.0)
}

#[test]
fn dmdc_mpc_on_a_perfect_link_holds_system_1_and_counts_every_packet() {
    let s = Scenario::paper(1).unwrap();
    let data = Dataset::generate(&s, &DatasetConfig { trajectories: 20, ..Default::default() }, 1).unwrap();
    let dmdc = Dmdc::fit(&data.train).unwrap();
    let cfg = ControlConfig { episodes: 4, ..Default::default() };
    let out = run_control(&s, ControllerKind::DmdcMpc, None, Some(&dmdc), &perfect(), &cfg).unwrap();
    assert!(out.score >= 0.9, "{out:?}");
    assert!(out.reference_score >= 0.95);
    assert_eq!(out.uplink_packets, 4 * 251);
    assert_eq!(out.uplink_delivered, out.uplink_packets);
    assert_eq!(out.uplink_bits, out.uplink_packets * 4 * 32);
    // At 5 dB about a quarter of the packets are lost, and the loop knows it.
    let lossy =
        run_control(&s, ControllerKind::DmdcMpc, None, Some(&dmdc), &LinkParams::with_snr_db(5.0), &cfg)
            .unwrap();
    let lost = 1.0 - lossy.uplink_delivered as f64 / lossy.uplink_packets as f64;
    assert!((0.2..0.35).contains(&lost), "loss rate {lost}");
}

#[test]
fn latent_controllers_run_and_send_d_values_a_packet() {
    let s = Scenario::paper(1).unwrap();
    let data = Dataset::generate(&s, &DatasetConfig { trajectories: 20, ..Default::default() }, 1).unwrap();
    let dsk = train_dsk(&DskConfig { latent_dim: 2, max_epochs: 5, ..Default::default() }, &data).unwrap();
    let cfg = ControlConfig { episodes: 2, ..Default::default() };
    for kind in [ControllerKind::LatentMpc, ControllerKind::DecodedLqr] {
        let out =
            run_control(&s, kind, Some(&dsk.model), None, &LinkParams::with_snr_db(15.0), &cfg).unwrap();
        assert!((0.0..=1.0).contains(&out.score), "{out:?}");
        assert_eq!(out.uplink_bits, out.uplink_packets * 2 * 32, "{kind:?}");
        assert!(out.uplink_delivered < out.uplink_packets);
    }
    assert!(run_control(&s, ControllerKind::LatentMpc, None, None, &perfect(), &cfg).is_err());
}
