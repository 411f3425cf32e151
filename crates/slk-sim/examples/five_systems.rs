//! The five systems of the paper under their own LQR, sending full states over a lossy link.
//!
//! `cargo run --release -p slk-sim --example five_systems [-- --snr-db 15 --episodes 20 --seed 0]`
//!
//! The sensor sends the state uplink every period; when a packet is lost the controller predicts
//! the state with the linearised model and the input it commanded. The command goes downlink;
//! when it is lost the actuator holds its last input. Printed per system: loss rates, the mean
//! final position error, the score of docs/control.md and the reference score (exact state, perfect link).

use nalgebra::{Matrix4, Vector4};
use slk_channel::{Direction, Link, LinkParams, Outage};
use slk_sim::{Scenario, State, stream_rng};

struct Args {
    snr_db: f64,
    episodes: u64,
    seed: u64,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args { snr_db: 15.0, episodes: 20, seed: 0 };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--snr-db" => a.snr_db = value()?.parse().map_err(|e| format!("--snr-db: {e}"))?,
            "--episodes" => a.episodes = value()?.parse().map_err(|e| format!("--episodes: {e}"))?,
            "--seed" => a.seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "-h" | "--help" => {
                println!("five_systems [--snr-db DB (15)] [--episodes N (20)] [--seed S (0)]");
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument `{other}` (try --help)")),
        }
    }
    if a.episodes == 0 {
        return Err("--episodes must be >= 1".into());
    }
    Ok(a)
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let link_params = LinkParams::with_snr_db(args.snr_db);
    link_params.validate()?;
    println!(
        "five systems, LQR over a {} dB link (closed-form outage {:.1} %), {} episodes, seed {}",
        args.snr_db,
        100.0 * Outage::of(&link_params).probability,
        args.episodes,
        args.seed
    );
    println!(
        "| system | uplink loss % | downlink loss % | final |p-β| (m) | score | reference score | uplink kbit |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for id in 1..=5u8 {
        let s = Scenario::paper(id)?;
        let rf = s.rule_follower()?;
        let (a, b) = rf.plant.linearize_upright();
        let xs = s.setpoint();
        let mut link = Link::new(link_params, args.seed ^ (u64::from(id) << 32))?;
        let (mut score, mut reference, mut final_err) = (0.0, 0.0, 0.0);
        for e in 0..args.episodes {
            let stream = (u64::from(id) << 40) | e;
            let mut rng = stream_rng(args.seed, stream);
            let x0 = s.initial.sample(&mut rng);
            // Reference: exact state, perfect link, same initial state and noise stream.
            let ideal = rf.episode(x0, false, &mut rng.clone())?;
            reference += s.score.score(&ideal.states, s.system.beta);
            let states = over_link(&s, &rf, &a, &b, &xs, x0, &mut link, &mut rng);
            score += s.score.score(&states, s.system.beta);
            final_err += (states[states.len() - 1][0] - s.system.beta).abs();
        }
        let n = args.episodes as f64;
        let led = link.ledger();
        println!(
            "| {id} | {:.2} | {:.2} | {:.3} | {:.3} | {:.3} | {:.1} |",
            100.0 * led.uplink.loss_rate(),
            100.0 * led.downlink.loss_rate(),
            final_err / n,
            score / n,
            reference / n,
            led.uplink.bits_attempted as f64 / 1e3
        );
    }
    Ok(())
}

/// One episode with state packets up and command packets down.
#[allow(clippy::too_many_arguments)]
fn over_link(
    s: &Scenario,
    rf: &slk_sim::RuleFollower,
    a: &Matrix4<f64>,
    b: &Vector4<f64>,
    xs: &State,
    x0: State,
    link: &mut Link,
    rng: &mut slk_sim::SimRng,
) -> Vec<State> {
    let mut x = x0;
    let mut estimate = *xs; // nothing received yet
    let (mut commanded, mut applied) = (0.0, 0.0);
    let mut states = vec![x];
    for _ in 0..s.steps {
        let mut packet = x;
        if link.transmit(Direction::Uplink, &mut packet).delivered {
            estimate = packet;
        } else {
            let dev = Vector4::from_fn(|i, _| estimate[i] - xs[i]);
            let pred = a * dev + b * commanded;
            estimate = core::array::from_fn(|i| xs[i] + pred[i]);
        }
        commanded = rf.plant.saturate(rf.lqr.control(&estimate));
        let mut cmd = [commanded];
        if link.transmit(Direction::Downlink, &mut cmd).delivered {
            applied = cmd[0];
        }
        x = rf.plant.step_noisy(&x, applied, rng);
        states.push(x);
    }
    states
}
