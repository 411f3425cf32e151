//! The experiment's grid: the methods every table is mapped from, and the units of work
//! (one per latent width, SNR, seed and L5 weight) in the order they run and are reported.

use serde::{Deserialize, Serialize};

use crate::config::Config;

/// A method of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The paper's method: DSK on the reference system, DSK + LSK (10 % of the data) elsewhere.
    Proposed,
    /// The proposed method with phase 2 refitting the normalisation on the target system's
    /// data; run when the config's phase 2 uses the reference's statistics.
    ProposedPerSystem,
    /// The proposed method with phase 2 keeping the reference system's normalisation; run
    /// when the config's phase 2 refits it per system.
    ProposedReference,
    /// Baseline 1: a full model per system on all its data, with the logic loss.
    Individual,
    /// Baseline 2: one model on the pooled data of every system.
    Shared,
    /// Floor: `x̃_{k+1} = x_k`.
    Persistence,
    /// Floor: least-squares linear model on full states, fitted on the system's received data.
    Dmdc,
}

impl Method {
    /// Every method in report order.
    pub const ALL: [Method; 7] = [
        Method::Proposed,
        Method::ProposedPerSystem,
        Method::ProposedReference,
        Method::Individual,
        Method::Shared,
        Method::Persistence,
        Method::Dmdc,
    ];

    /// The learned methods (every one but the floors), in report order.
    pub const LEARNED: [Method; 5] = [
        Method::Proposed,
        Method::ProposedPerSystem,
        Method::ProposedReference,
        Method::Individual,
        Method::Shared,
    ];

    /// Whether this is one of the proposed method's readings (trained by phase 2 on a target).
    pub fn is_proposed(self) -> bool {
        matches!(self, Method::Proposed | Method::ProposedPerSystem | Method::ProposedReference)
    }

    /// The name used in reports and file names.
    pub fn name(self) -> &'static str {
        match self {
            Method::Proposed => "proposed",
            Method::ProposedPerSystem => "proposed-per-system",
            Method::ProposedReference => "proposed-reference",
            Method::Individual => "individual",
            Method::Shared => "shared",
            Method::Persistence => "persistence",
            Method::Dmdc => "dmdc",
        }
    }
}

/// One cell of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Unit {
    /// Latent dimension d.
    pub latent_dim: usize,
    /// Mean link SNR (dB).
    pub snr_db: f64,
    /// Seed of data, initialisation, shuffling, link and episodes.
    pub seed: u64,
    /// L5 weight.
    pub goal: f64,
}

impl Unit {
    /// A file-name-safe identifier, e.g. `d2_snr15_seed0_goal0`.
    pub fn name(&self) -> String {
        format!("d{}_snr{}_seed{}_goal{}", self.latent_dim, self.snr_db, self.seed, self.goal)
    }
}

/// Every unit of a config, in report order (d, SNR, seed, L5 weight).
pub fn units(cfg: &Config) -> Vec<Unit> {
    let mut out = Vec::new();
    for &latent_dim in &cfg.latent_dims {
        for &snr_db in &cfg.snr_db {
            for &seed in &cfg.seeds {
                for &goal in &cfg.goal_weights {
                    out.push(Unit { latent_dim, snr_db, seed, goal });
                }
            }
        }
    }
    out
}
