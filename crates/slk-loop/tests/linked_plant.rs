//! The agent-driven loop of the Gymnasium environment ([`LinkedPlant`], what `slk.LinkedPlants`
//! steps) is the experiment's closed loop: an agent that sends the inputs the experiment's
//! controller sent sees the experiment's episode step for step, bit for bit: the same states,
//! applied inputs, packets delivered each way, observations, and score.

use slk_channel::LinkParams;
use slk_loop::{ControlConfig, Controller, Dmdc, LinkedPlant, run_control_recorded};
use slk_sim::{Dataset, DatasetConfig, Scenario};

fn check(
    scenario: &Scenario,
    controller: Controller<'_>,
    sensor: Option<&slk_core::Model>,
    snr_db: f64,
    seed: u64,
) {
    let link = LinkParams { mean_snr_db: snr_db, ..LinkParams::default() };
    let cfg =
        ControlConfig { episodes: 1, packet_inputs: 1, tracking: false, seed, ..ControlConfig::default() };
    let summary = run_control_recorded(scenario, controller, &link, &cfg, true).unwrap();
    let log = summary.episode.expect("the first episode is recorded");
    let rf = scenario.rule_follower().unwrap();
    let mut env = LinkedPlant::start(scenario, &link, sensor, true, seed).unwrap();
    let steps = log.applied.len();
    assert_eq!(steps, scenario.steps, "the experiment's episode ran to its end");
    let mut score = scenario.score.share(0, env.state(), scenario.system.beta);
    for k in 0..steps {
        assert_eq!(*env.state(), log.states[k], "state at k = {k}");
        let (seen, arrived) = env.observation();
        assert_eq!(arrived, log.uplink[k], "uplink at k = {k}");
        if arrived && sensor.is_none() {
            assert_eq!(seen, &log.estimates[k][..], "observation at k = {k}");
        }
        assert_eq!(log.packets[k].len(), 1, "one input a packet");
        assert!(env.step(&rf.plant, sensor, log.packets[k][0]).unwrap(), "the plant stays finite");
        assert_eq!(env.applied(), log.applied[k], "input applied at k = {k}");
        score += scenario.score.share(k + 1, env.state(), scenario.system.beta);
    }
    assert_eq!(*env.state(), log.states[steps]);
    let lost = log.downlink.iter().filter(|d| !**d).count() as u64;
    assert_eq!(env.ledger().downlink.packets_attempted - env.ledger().downlink.packets_delivered, lost);
    assert!((score - summary.score).abs() < 1e-12, "return {score} against the score {}", summary.score);
    if snr_db < 10.0 {
        assert!(lost > 10, "the link drops packets at {snr_db} dB ({lost} lost)");
    }
}

#[test]
fn an_agent_sending_the_experiments_inputs_sees_the_experiments_episode() {
    for (system, snr_db, seed) in [(3, 5.0, 7), (1, 15.0, 0)] {
        let scenario = Scenario::paper(system).unwrap();
        let data_cfg =
            DatasetConfig { trajectories: 20, train_frac: 1.0, validation_frac: 0.0, explore: true };
        let data = Dataset::generate(&scenario, &data_cfg, seed).unwrap();
        let dmdc = Dmdc::fit(&data.train).unwrap();
        check(&scenario, Controller::DmdcMpc(&dmdc), None, snr_db, seed);
    }
}

#[test]
fn the_latent_payload_is_the_experiments_too() {
    let model = slk_core::Model::from_bytes(include_bytes!("../../slk-core/models/sensor_d2.slk")).unwrap();
    let scenario = Scenario::paper(1).unwrap();
    check(&scenario, Controller::OracleLqr(&model), Some(&model), 5.0, 3);
}
