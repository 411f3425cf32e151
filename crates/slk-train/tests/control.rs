//! Closed loop over the link: the floor controls, the accounting adds up, losses show, and
//! packetised predictive control plays its buffer.

use slk_channel::LinkParams;
use slk_loop::{
    ControlConfig, Controller, Dmdc, GoalFrame, episode_start, run_control, run_control_goal,
    run_control_recorded,
};
use slk_model::train::{DskConfig, train_dsk};
use slk_sim::{Dataset, DatasetConfig, Scenario};

/// The loop without packetised control: one input per packet, no ack bit, no tracking.
fn plain() -> ControlConfig {
    ControlConfig { packet_inputs: 1, ack: false, tracking: false, ..Default::default() }
}

fn perfect() -> LinkParams {
    LinkParams::with_snr_db(150.0)
}

fn dmdc_of(system: u8) -> (Scenario, Dmdc) {
    let s = Scenario::paper(system).unwrap();
    let data = Dataset::generate(&s, &DatasetConfig { trajectories: 20, ..Default::default() }, 1).unwrap();
    let dmdc = Dmdc::fit(&data.train).unwrap();
    (s, dmdc)
}

#[test]
fn dmdc_mpc_on_a_perfect_link_holds_system_1_and_counts_every_packet() {
    let (s, dmdc) = dmdc_of(1);
    let cfg = ControlConfig { episodes: 4, ..plain() };
    let out = run_control(&s, Controller::DmdcMpc(&dmdc), &perfect(), &cfg).unwrap();
    assert!(out.score >= 0.9, "{out:?}");
    assert!(out.reference_score >= 0.95);
    assert_eq!(out.uplink_packets, 4 * 251);
    assert_eq!(out.uplink_delivered, out.uplink_packets);
    assert_eq!(out.uplink_bits, out.uplink_packets * 4 * 32);
    assert_eq!(out.downlink_bits, out.downlink_packets * 32);
    // The floor's own model predicts the loop it runs, 10 and 20 steps ahead.
    let [e10, e20] = out.loop_prediction_error;
    assert!(e10.unwrap() > 0.0 && e10.unwrap() <= e20.unwrap(), "{:?}", out.loop_prediction_error);
    // At 5 dB about a quarter of the packets are lost, and the loop knows it.
    let lossy = run_control(&s, Controller::DmdcMpc(&dmdc), &LinkParams::with_snr_db(5.0), &cfg).unwrap();
    let lost = 1.0 - lossy.uplink_delivered as f64 / lossy.uplink_packets as f64;
    assert!((0.2..0.35).contains(&lost), "loss rate {lost}");
}

#[test]
fn latent_controllers_run_and_send_d_values_a_packet() {
    let s = Scenario::paper(1).unwrap();
    let data = Dataset::generate(&s, &DatasetConfig { trajectories: 20, ..Default::default() }, 1).unwrap();
    let dsk = train_dsk(&DskConfig { latent_dim: 2, max_epochs: 5, ..Default::default() }, &data).unwrap();
    let cfg = ControlConfig { episodes: 2, ..plain() };
    let plant = slk_loop::Dmdc::fit(&data.train).unwrap();
    let model = &dsk.model;
    for controller in [
        Controller::LatentMpc(model),
        Controller::DecodedMpc { model, plant: &plant },
        Controller::DecodedLqr { model, plant: &plant },
        Controller::OracleLqr(model),
    ] {
        let out = run_control(&s, controller, &LinkParams::with_snr_db(15.0), &cfg).unwrap();
        assert!((0.0..=1.0).contains(&out.score), "{out:?}");
        assert_eq!(out.uplink_bits, out.uplink_packets * 2 * 32, "{controller:?}");
        assert!(out.uplink_delivered < out.uplink_packets);
    }
}

#[test]
fn without_losses_the_plan_length_and_the_ack_bit_change_nothing_but_the_bits() {
    let (s, dmdc) = dmdc_of(2);
    let base = ControlConfig { episodes: 2, ..plain() };
    let one = run_control_recorded(&s, Controller::DmdcMpc(&dmdc), &perfect(), &base, true).unwrap();
    for (m, ack) in [(1, true), (5, false), (5, true)] {
        let cfg = ControlConfig { packet_inputs: m, ack, ..base };
        let other = run_control_recorded(&s, Controller::DmdcMpc(&dmdc), &perfect(), &cfg, true).unwrap();
        let (a, b) = (one.episode.as_ref().unwrap(), other.episode.as_ref().unwrap());
        assert_eq!(a.states, b.states, "M = {m}, ack {ack}");
        assert_eq!(a.applied, b.applied);
        assert_eq!(one.score.to_bits(), other.score.to_bits());
        assert_eq!(other.buffered_steps, 0);
        let ack_bits = if ack { other.uplink_packets } else { 0 };
        assert_eq!(other.uplink_bits, one.uplink_bits + ack_bits);
        assert_eq!(other.downlink_bits, m as u64 * 32 * other.downlink_packets, "M = {m}");
    }
}

#[test]
fn through_downlink_losses_the_actuator_plays_the_buffered_plan_value_by_value() {
    let (s, dmdc) = dmdc_of(3);
    let m = 4;
    let cfg = ControlConfig { episodes: 1, packet_inputs: m, ..plain() };
    let out = run_control_recorded(&s, Controller::DmdcMpc(&dmdc), &LinkParams::with_snr_db(5.0), &cfg, true)
        .unwrap();
    let log = out.episode.as_ref().unwrap();
    let (mut buffered, mut held, mut last): (u64, u64, Option<usize>) = (0, 0, None);
    for k in 0..log.applied.len() {
        if log.downlink[k] {
            assert_eq!(log.applied[k], log.packets[k][0], "k = {k}");
            last = Some(k);
            continue;
        }
        match last {
            Some(j) if k - j < log.packets[j].len() => {
                assert_eq!(log.applied[k], log.packets[j][k - j], "k = {k}, plan of {j}");
                buffered += 1;
            }
            Some(_) => {
                assert_eq!(log.applied[k], log.applied[k - 1], "k = {k}: held");
                held += 1;
            }
            None => assert_eq!(log.applied[k], 0.0),
        }
    }
    assert!(buffered > 10, "the 5 dB link must lose some downlink packets: {buffered}");
    assert_eq!(buffered, out.buffered_steps);
    assert!(held > 0 || buffered > 0);
    assert!(log.packets.iter().all(|p| p.len() <= m));
    // Bits: M values of 32 bits in every downlink packet but the floor's first ones before
    // its first state arrives (a plan of one zero).
    let values: u64 = log.packets.iter().map(|p| p.len() as u64).sum();
    assert_eq!(out.downlink_bits, values * 32);
}

#[test]
fn tracking_sends_the_reference_corrects_the_plan_and_holds_system_1_at_5_db() {
    let (s, dmdc) = dmdc_of(1);
    let buffered = ControlConfig { episodes: 6, packet_inputs: 10, ack: true, ..plain() };
    let tracked = ControlConfig { tracking: true, ..buffered };
    // Perfect link: the reference is the state the plant measured, up to the link's
    // quantisation, so the corrections are tiny; every packet carries 4 more values.
    let a = run_control_recorded(&s, Controller::DmdcMpc(&dmdc), &perfect(), &buffered, true).unwrap();
    let b = run_control_recorded(&s, Controller::DmdcMpc(&dmdc), &perfect(), &tracked, true).unwrap();
    assert!(b.tracking && !a.tracking);
    let (la, lb) = (a.episode.as_ref().unwrap(), b.episode.as_ref().unwrap());
    let worst = la.applied.iter().zip(&lb.applied).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(worst > 0.0 && worst < 1e-2, "max |Δu| {worst}");
    assert!(lb.packets.iter().all(|p| p.len() == 4 + 10), "{:?}", lb.packets[0].len());
    assert_eq!(b.solver_failures, 0);
    assert_eq!(b.downlink_bits, b.downlink_packets * (4 + 10) * 32);
    assert_eq!(a.downlink_bits, a.downlink_packets * 10 * 32);
    // 5 dB: the floor's score on the most unstable plant rises with tracking (its model from
    // the default data set, ten episodes).
    let data = Dataset::generate(&s, &DatasetConfig::default(), 0).unwrap();
    let dmdc = Dmdc::fit(&data.train).unwrap();
    let lossy = LinkParams::with_snr_db(5.0);
    let (buffered, tracked) =
        (ControlConfig { episodes: 10, ..buffered }, ControlConfig { episodes: 10, ..tracked });
    let a = run_control(&s, Controller::DmdcMpc(&dmdc), &lossy, &buffered).unwrap();
    let b = run_control(&s, Controller::DmdcMpc(&dmdc), &lossy, &tracked).unwrap();
    let (ra, rb) = (a.score / a.reference_score, b.score / b.reference_score);
    assert!(rb > ra + 0.05 && rb >= 0.8, "tracking {rb:.3} vs buffer alone {ra:.3}");
}

#[test]
fn no_evaluation_episode_starts_where_a_data_trajectory_starts() {
    for system in 1..=5u8 {
        let s = Scenario::paper(system).unwrap();
        for seed in [0u64, 1, 4] {
            let data = Dataset::generate(&s, &DatasetConfig::default(), seed).unwrap();
            let starts: Vec<_> = data.all().map(|t| t.states[0]).collect();
            assert_eq!(starts.len(), 100);
            for e in 0..20 {
                let (x0, _) = episode_start(&s, seed, e);
                assert!(
                    !starts.contains(&x0),
                    "system {system}, seed {seed}: episode {e} starts on a data trajectory"
                );
            }
        }
    }
    // The loop itself starts where `episode_start` says.
    let (s, dmdc) = dmdc_of(1);
    let cfg = ControlConfig { episodes: 1, seed: 3, ..plain() };
    let out = run_control_recorded(&s, Controller::DmdcMpc(&dmdc), &perfect(), &cfg, true).unwrap();
    assert_eq!(out.episode.unwrap().states[0], episode_start(&s, 3, 0).0);
}

#[test]
fn a_goal_moved_by_nothing_is_the_loop_itself_and_a_bad_move_is_an_error() {
    let s = Scenario::paper(2).unwrap();
    let data = Dataset::generate(&s, &DatasetConfig { trajectories: 20, ..Default::default() }, 1).unwrap();
    let dsk = train_dsk(&DskConfig { latent_dim: 2, max_epochs: 5, ..Default::default() }, &data).unwrap();
    let plant = Dmdc::fit(&data.train).unwrap();
    let cfg = ControlConfig { episodes: 2, ..Default::default() };
    let link = LinkParams::with_snr_db(15.0);
    for c in [Controller::DecodedMpc { model: &dsk.model, plant: &plant }, Controller::DmdcMpc(&plant)] {
        let at = run_control(&s, c, &link, &cfg).unwrap();
        for frame in [GoalFrame::Absolute, GoalFrame::Relative] {
            assert_eq!(run_control_goal(&s, c, &link, &cfg, 0.0, frame).unwrap(), at, "{frame:?}");
        }
    }
    let err = run_control_goal(&s, Controller::DmdcMpc(&plant), &link, &cfg, f64::NAN, GoalFrame::Relative);
    assert!(err.unwrap_err().to_string().contains("goal delta"));
}

#[test]
fn the_floor_in_the_goals_frame_scores_the_moved_goal_as_the_absolute_one_does() {
    // The full-state floor with a moved goal: the relative frame shifts what the sensor sends
    // and the target by the same Δ, and the cart's dynamics do not depend on its position, so
    // on a perfect link both frames hold the moved target.
    let (s, dmdc) = dmdc_of(2);
    let cfg = ControlConfig { episodes: 3, ..plain() };
    for frame in [GoalFrame::Absolute, GoalFrame::Relative] {
        let out = run_control_goal(&s, Controller::DmdcMpc(&dmdc), &perfect(), &cfg, 0.5, frame).unwrap();
        assert!(out.score >= 0.9 * out.reference_score && out.reference_score > 0.9, "{frame:?}: {out:?}");
    }
}
