//! The plant end of a loop: the true plant with its process noise, the sensor and the actuator.
//! [`PlantSide`] is what [`crate::PlantLoop`] steps for every runner of the experiment, and
//! what [`LinkedPlant`] steps for an agent outside (the Gymnasium environment of the Python
//! package): the same initial state, noise, link draws and actuator on the same seed.

use slk_channel::{Direction, Link, LinkParams};
use slk_core::Model;
use slk_core::layout::MAX_D;
use slk_sim::{CartPole, Scenario, SimRng, State, Stream};

use crate::control::{Actuator, OnLoss, episode_start};
use crate::error::Result;

/// The true plant of one episode: its state, its process-noise stream and its actuator.
#[derive(Debug, Clone)]
pub struct PlantSide {
    x: State,
    rng: SimRng,
    actuator: Actuator,
    k: usize,
}

impl PlantSide {
    /// Episode `e` of the closed loop with control seed `seed` (the config's `[control] seed`):
    /// its initial state and process noise, an actuator that has received nothing.
    pub fn start(scenario: &Scenario, seed: u64, e: u64, on_loss: OnLoss) -> Self {
        let (x0, rng) = episode_start(scenario, seed, e);
        PlantSide::from_parts(x0, rng, on_loss)
    }

    /// A plant side from state `x0`, its process noise then drawn from `rng`.
    pub fn from_parts(x0: State, rng: SimRng, on_loss: OnLoss) -> Self {
        PlantSide { x: x0, rng, actuator: Actuator::new(on_loss), k: 0 }
    }

    /// The true state now.
    pub fn state(&self) -> &State {
        &self.x
    }

    /// Sampling periods stepped so far.
    pub fn period(&self) -> usize {
        self.k
    }

    /// The actuator (its plan, buffer and last input).
    pub fn actuator(&self) -> &Actuator {
        &self.actuator
    }

    /// The actuator takes this period's downlink packet (`None` when lost or none was sent)
    /// and returns the input it plays.
    pub fn receive(&mut self, packet: Option<&[f64]>) -> f64 {
        self.actuator.receive(packet)
    }

    /// One sampling period of `plant` under `u` (saturated by the plant) with process noise;
    /// false when the state left the finite numbers (the episode is over; the state stays the
    /// last finite one).
    pub fn step(&mut self, plant: &CartPole, u: f64) -> bool {
        self.k += 1;
        let x = plant.step_noisy(&self.x, u, &mut self.rng);
        let finite = x.iter().all(|v| v.is_finite());
        if finite {
            self.x = x;
        }
        finite
    }
}

/// Episode `e`'s private link of system `system` with control seed `seed`.
pub fn episode_link(params: &LinkParams, seed: u64, system: u8, e: u64) -> Result<Link> {
    Ok(Link::with_stream(*params, seed, Stream::EpisodeLink { system, index: e }.id())?)
}

/// The sensor's payload for the measured state `xm` into `out` (cleared first): the latent of
/// `model`, or the state itself without one.
pub fn sensor_payload(model: Option<&Model>, xm: &State, out: &mut Vec<f64>) -> Result<()> {
    out.clear();
    match model {
        Some(m) => {
            let mut z = [0f32; MAX_D];
            let z = &mut z[..m.dims().d];
            m.encode(&xm.map(|v| v as f32), z)?;
            out.extend(z.iter().map(|&v| f64::from(v)));
        }
        None => out.extend_from_slice(xm),
    }
    Ok(())
}

/// One plant on its private link driven by an agent outside: every period the sensor's packet
/// goes up (the state, or a model's latent), the agent's input comes down, the actuator holds
/// its last input when the downlink loses it, and the plant steps. Episode 0 of the closed loop
/// of [`crate::run_control`] on the same seed: the same initial state, process noise and link
/// draws, so an agent that sends the experiment's inputs sees the experiment's episode.
#[derive(Debug, Clone)]
pub struct LinkedPlant {
    side: PlantSide,
    link: Link,
    downlink: bool,
    /// The last payload that arrived (zeros before the first).
    seen: Vec<f64>,
    arrived: bool,
    failed: bool,
    payload: Vec<f64>,
}

impl LinkedPlant {
    /// Episode 0 of system `scenario` with seed `seed` on a link of `params`, the sensor sending
    /// `sensor`'s latent (or the state); `downlink` false applies inputs without a link. The
    /// initial state's packet has gone up.
    pub fn start(
        scenario: &Scenario,
        params: &LinkParams,
        sensor: Option<&Model>,
        downlink: bool,
        seed: u64,
    ) -> Result<Self> {
        let width = sensor.map_or(4, |m| m.dims().d);
        let mut lp = LinkedPlant {
            side: PlantSide::start(scenario, seed, 0, OnLoss::Hold),
            link: episode_link(params, seed, scenario.system.id, 0)?,
            downlink,
            seen: vec![0.0; width],
            arrived: false,
            failed: false,
            payload: Vec::with_capacity(width),
        };
        lp.sense(sensor)?;
        Ok(lp)
    }

    fn sense(&mut self, sensor: Option<&Model>) -> Result<()> {
        sensor_payload(sensor, &self.side.x, &mut self.payload)?;
        self.arrived = self.link.transmit(Direction::Uplink, &mut self.payload).delivered;
        if self.arrived {
            self.seen.clone_from(&self.payload);
        }
        Ok(())
    }

    /// What the agent sees: the last payload that arrived, and whether this period's did.
    pub fn observation(&self) -> (&[f64], bool) {
        (&self.seen, self.arrived)
    }

    /// One period under the agent's input `u` (N): down the link (when there is one), played
    /// or held by the actuator, the plant stepped, the next state's packet sent up. Returns
    /// false when the state left the finite numbers (the episode has terminated; nothing is sent).
    pub fn step(&mut self, plant: &CartPole, sensor: Option<&Model>, u: f64) -> Result<bool> {
        let mut packet = [u];
        let delivered = !self.downlink || self.link.transmit(Direction::Downlink, &mut packet).delivered;
        let applied = self.side.receive(delivered.then_some(&packet[..]));
        if !self.side.step(plant, applied) {
            self.failed = true;
            self.arrived = false;
            return Ok(false);
        }
        self.sense(sensor)?;
        Ok(true)
    }

    /// The true state now.
    pub fn state(&self) -> &State {
        self.side.state()
    }

    /// The input the actuator applied last (0 before the first).
    pub fn applied(&self) -> f64 {
        self.side.actuator().applied()
    }

    /// Periods stepped in this episode.
    pub fn period(&self) -> usize {
        self.side.period()
    }

    /// Whether the state left the finite numbers.
    pub fn failed(&self) -> bool {
        self.failed
    }

    /// The link's ledger (packets and bits sent and delivered each way).
    pub fn ledger(&self) -> &slk_channel::Ledger {
        self.link.ledger()
    }
}
