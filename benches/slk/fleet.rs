//! slk-loop's fleet: one sampling period of 1,000 plants on one shared cell (uplink frame,
//! every controller, downlink frame, actuators, plants), with the fastest learned controller
//! (decoded LQR on a d = 2 model) and with the full-state floor's MPC. Every plant is a member
//! of the fleet experiment's family with its own DMDc model fitted on its own data; the d = 2
//! model is one phase-1 fit shared by every plant (the speed does not depend on which model).

use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput};
use slk_channel::Policy;
use slk_loop::{ControlConfig, Controller, Dmdc, Fleet, FleetMember, FleetOptions, FleetPlants};
use slk_model::train::{DskConfig, train_dsk};
use slk_sim::{Dataset, DatasetConfig, Scenario};
use slk_train::config::Config;
use slk_train::experiment::{FleetConfig, family};

/// Plants in the benchmarked fleet.
const N: usize = 1000;

pub fn bench(c: &mut Criterion) {
    let cfg = Config::default();
    let fleet_cfg = FleetConfig::default();
    let drawn = family(&cfg, &fleet_cfg, 0, N).unwrap();
    let small = DatasetConfig { trajectories: 10, ..Default::default() };
    let floors: Vec<Dmdc> = drawn
        .iter()
        .enumerate()
        .map(|(i, (s, _))| Dmdc::fit(&Dataset::generate(s, &small, i as u64).unwrap().train).unwrap())
        .collect();
    let data = Dataset::generate(&Scenario::paper(1).unwrap(), &DatasetConfig::default(), 0).unwrap();
    let model =
        train_dsk(&DskConfig { latent_dim: 2, max_epochs: 3, ..Default::default() }, &data).unwrap().model;
    let control = ControlConfig { packet_inputs: fleet_cfg.packet_inputs, ..ControlConfig::default() };
    let mut g = c.benchmark_group("fleet");
    g.sample_size(10);
    g.throughput(Throughput::Elements(N as u64));
    for name in ["decoded-lqr", "dmdc-mpc"] {
        let members: Vec<FleetMember<'_>> = drawn
            .iter()
            .zip(&floors)
            .enumerate()
            .map(|(i, ((s, p), f))| FleetMember {
                scenario: s,
                controller: match name {
                    "decoded-lqr" => Controller::DecodedLqr { model: &model, plant: f },
                    _ => Controller::DmdcMpc(f),
                },
                distance_m: p.distance_m,
                seed: i as u64,
                error_rate: 0.1,
                growth: 1.0,
            })
            .collect();
        let options = FleetOptions { policy: Policy::ModelDriven, ..fleet_cfg.options };
        // Each sample steps a fresh fleet from period 1 on: the set-up and the first period
        // (where the cell plans every plant's slots once, 2,000 fading draws per packet size)
        // are not timed.
        g.bench_function(BenchmarkId::new("period_1000", name), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                let mut left = iters;
                while left > 0 {
                    let mut plants = FleetPlants::new(&members, &control).unwrap();
                    let mut fleet = Fleet::new(&members, &mut plants, &options, &control, 0).unwrap();
                    fleet.step().unwrap();
                    let t0 = Instant::now();
                    while left > 0 && !fleet.done() {
                        fleet.step().unwrap();
                        left -= 1;
                    }
                    total += t0.elapsed();
                }
                total
            })
        });
    }
    g.finish();
}
