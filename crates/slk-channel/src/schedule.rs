//! Who gets a shared frame's slots (docs/fleet.md#schedulers): each policy only orders the
//! plants that asked; one first-fit packer grants slots in that order until the frame is full.

use serde::{Deserialize, Serialize};

use crate::cell::Grant;

/// One plant's request for a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Request {
    /// The plant (its index in the cell).
    pub plant: usize,
    /// Slots its packet needs at its mean SNR less the margin.
    pub slots: usize,
    /// Bits of its packet.
    pub bits: u64,
    /// Periods since the controller last heard from the plant (its age of information).
    pub age: u64,
    /// Whether the plant asked to send: its measurement departs from what the controller's
    /// plan predicts (always true for policies that ignore it).
    pub triggered: bool,
    /// How little the controller trusts its prediction of the plant now (larger: less).
    pub uncertainty: f64,
}

/// The scheduling policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Policy {
    /// Plants in turn, starting after the last one served.
    RoundRobin,
    /// Oldest information first: the largest age, ties by plant index.
    OldestFirst,
    /// The model's: plants whose measurement departs from the plan's prediction first, each
    /// group by the controller's uncertainty, largest first; the others only in slots left.
    ModelDriven,
}

impl Policy {
    /// Every policy, in report order.
    pub const ALL: [Policy; 3] = [Policy::RoundRobin, Policy::OldestFirst, Policy::ModelDriven];

    /// Its name in results.
    pub fn name(self) -> &'static str {
        match self {
            Policy::RoundRobin => "round-robin",
            Policy::OldestFirst => "oldest-first",
            Policy::ModelDriven => "model-driven",
        }
    }
}

/// A policy with its state (round-robin's turn) and scratch space.
#[derive(Debug, Clone, PartialEq)]
pub struct Scheduler {
    policy: Policy,
    next: usize,
    order: Vec<usize>,
}

impl Scheduler {
    /// A scheduler of `policy` that has served no one yet.
    pub fn new(policy: Policy) -> Self {
        Scheduler { policy, next: 0, order: Vec::new() }
    }

    /// Its policy.
    pub fn policy(&self) -> Policy {
        self.policy
    }

    /// Grants `slots` slots among `requests` into `out` (cleared first), in frame order.
    pub fn grant(&mut self, requests: &[Request], slots: usize, out: &mut Vec<Grant>) {
        self.order.clear();
        self.order.extend(0..requests.len());
        let r = requests;
        match self.policy {
            Policy::RoundRobin => {
                let next = self.next;
                self.order.sort_by_key(|&i| (r[i].plant < next, r[i].plant));
            }
            Policy::OldestFirst => {
                self.order.sort_by(|&a, &b| r[b].age.cmp(&r[a].age).then(r[a].plant.cmp(&r[b].plant)))
            }
            Policy::ModelDriven => self.order.sort_by(|&a, &b| {
                (r[b].triggered.cmp(&r[a].triggered))
                    .then(r[b].uncertainty.total_cmp(&r[a].uncertainty))
                    .then(r[a].plant.cmp(&r[b].plant))
            }),
        }
        out.clear();
        let mut free = slots;
        let mut first_left = None;
        for &i in &self.order {
            if r[i].slots <= free {
                free -= r[i].slots;
                out.push(Grant { plant: r[i].plant, slots: r[i].slots, bits: r[i].bits });
            } else if first_left.is_none() {
                first_left = Some(r[i].plant);
            }
        }
        // Round-robin's turn goes on at the first plant left out (a smaller packet served past
        // it does not skip it), or after the last one served.
        if self.policy == Policy::RoundRobin {
            self.next = first_left.or(out.last().map(|g| g.plant + 1)).unwrap_or(self.next);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(plant: usize, slots: usize, age: u64, triggered: bool, uncertainty: f64) -> Request {
        Request { plant, slots, bits: 8 * slots as u64, age, triggered, uncertainty }
    }

    fn served(g: &[Grant]) -> Vec<usize> {
        g.iter().map(|g| g.plant).collect()
    }

    #[test]
    fn round_robin_takes_turns() {
        let rs: Vec<Request> = (0..5).map(|p| req(p, 2, 0, true, 0.0)).collect();
        let mut s = Scheduler::new(Policy::RoundRobin);
        let mut g = Vec::new();
        s.grant(&rs, 4, &mut g);
        assert_eq!(served(&g), [0, 1]);
        s.grant(&rs, 4, &mut g);
        assert_eq!(served(&g), [2, 3]);
        s.grant(&rs, 4, &mut g);
        assert_eq!(served(&g), [4, 0]);
    }

    #[test]
    fn a_small_packet_served_out_of_turn_does_not_skip_the_plants_before_it() {
        let rs: Vec<Request> = (0..6).map(|p| req(p, if p == 4 { 1 } else { 3 }, 0, true, 0.0)).collect();
        let mut s = Scheduler::new(Policy::RoundRobin);
        let mut g = Vec::new();
        let mut count = [0; 6];
        for _ in 0..12 {
            s.grant(&rs, 7, &mut g);
            g.iter().for_each(|g| count[g.plant] += 1);
        }
        // Every plant is served; none falls out of turn for good.
        assert!(count.iter().all(|&c| c >= 4), "{count:?}");
    }

    #[test]
    fn oldest_first_and_first_fit() {
        let rs = [req(0, 3, 1, true, 0.0), req(1, 3, 5, true, 0.0), req(2, 1, 2, true, 0.0)];
        let mut g = Vec::new();
        Scheduler::new(Policy::OldestFirst).grant(&rs, 4, &mut g);
        // Plant 1 (age 5) first, plant 2 (age 2) fits beside it, plant 0 does not.
        assert_eq!(served(&g), [1, 2]);
    }

    #[test]
    fn model_driven_serves_triggered_plants_it_trusts_least_first() {
        let rs = [
            req(0, 1, 9, false, 9.0),
            req(1, 1, 1, true, 0.5),
            req(2, 1, 1, true, 2.0),
            req(3, 1, 0, false, 0.1),
        ];
        let mut g = Vec::new();
        Scheduler::new(Policy::ModelDriven).grant(&rs, 3, &mut g);
        assert_eq!(served(&g), [2, 1, 0]);
    }
}
