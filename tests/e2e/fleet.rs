//! The fleet on one shared cell end to end: the quick fleet is deterministic, its pieces
//! (adaptation, runs, assembly) give the one-process result in any order, its numbers are
//! consistent, and a cell too small for anyone holds no one.

use slk_train::config::Config;
use slk_train::experiment::{adapt_fleet, assemble_fleet, fleet_jobs, run_fleet_experiment, run_fleet_job};
use slk_train::output::{capacity, fleet_markdown};

#[test]
fn the_quick_fleet_is_deterministic_and_its_pieces_give_the_same_result() {
    let cfg = Config::fleet_quick();
    let (a, timings) = run_fleet_experiment(&cfg, 0).unwrap();
    let (b, _) = run_fleet_experiment(&cfg, 1).unwrap();
    assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
    assert_eq!(timings.adapted, cfg.fleet.max_size() * cfg.fleet.seeds.len());
    // The pieces, in reverse job order, through JSON (as Ray tasks hand them over).
    let mut seeds = Vec::new();
    let mut runs = Vec::new();
    for &seed in &cfg.fleet.seeds {
        let (adapted, _) = adapt_fleet(&cfg, seed, 2).unwrap();
        let adapted: slk_train::experiment::AdaptedFleet =
            serde_json::from_str(&serde_json::to_string(&adapted).unwrap()).unwrap();
        for job in fleet_jobs(&cfg.fleet).iter().rev() {
            runs.push(run_fleet_job(&cfg, &adapted, job).unwrap());
        }
        seeds.push((seed, adapted.plants));
    }
    let c = assemble_fleet(&cfg, seeds, runs);
    assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&c).unwrap());
    // Every run's numbers add up.
    assert_eq!(a.runs.len(), cfg.fleet.seeds.len() * fleet_jobs(&cfg.fleet).len());
    for r in &a.runs {
        assert_eq!(r.members.len(), r.size);
        assert_eq!(r.held, r.members.iter().filter(|m| m.held(cfg.fleet.held_share)).count());
        let offered = r.slots[2];
        assert!(r.slots[0] <= offered && r.slots[1] <= offered, "{:?}", r.slots);
        for m in &r.members {
            assert!((0.0..=1.0).contains(&m.score) && (0.0..=1.0).contains(&m.reference_score));
            assert!(m.uplink_delivered <= m.uplink_granted && m.downlink_delivered <= m.downlink_granted);
            // A plan only goes down after an uplink arrived.
            assert!(m.downlink_granted <= m.uplink_delivered);
        }
    }
    let rows = capacity(&a);
    assert_eq!(rows.len(), cfg.fleet.loops.len() * cfg.fleet.policies.len());
    // Each loop's ceiling was run, in a cell with room for everyone.
    assert!(rows.iter().all(|r| r.ceiling.is_some()));
    for r in a.runs.iter().filter(|r| r.roomy) {
        assert_eq!(r.size, cfg.fleet.max_size());
        let granted: u64 = r.members.iter().map(|m| m.uplink_granted).sum();
        assert_eq!(granted, (r.size * 251) as u64, "every packet of every plant gets its slots");
    }
    let md = fleet_markdown(&a);
    assert!(md.contains("**In short.**") && md.contains("full-state dmdc-mpc"), "{md}");
}

#[test]
fn a_cell_too_small_for_any_packet_holds_no_plant_and_a_roomy_one_holds_more() {
    let mut cfg = Config::fleet_quick();
    cfg.fleet.sizes = vec![4];
    cfg.fleet.policies = vec![slk_channel::Policy::RoundRobin];
    cfg.fleet.options.cell.slots = 1;
    let (tiny, _) = run_fleet_experiment(&cfg, 0).unwrap();
    for r in tiny.runs.iter().filter(|r| !r.roomy) {
        assert!(r.members.iter().all(|m| m.uplink_granted == 0), "{:?}", r.fleet_loop);
        assert_eq!(r.held, 0);
    }
    cfg.fleet.options.cell.slots = 1000;
    let (roomy, _) = run_fleet_experiment(&cfg, 0).unwrap();
    let floor = roomy.runs.iter().find(|r| r.fleet_loop.latent_dim.is_none() && !r.roomy).unwrap();
    assert_eq!(floor.held, 4, "the floor on its own data holds every plant with room to spare");
}
