//! Seeded random streams: one independent, portable ChaCha8 stream per (seed, purpose).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The generator used everywhere in slk-sim (portable: same seed, same bits on every platform).
pub type SimRng = ChaCha8Rng;

/// Independent stream number `stream` of the run seeded with `seed`.
pub fn stream_rng(seed: u64, stream: u64) -> SimRng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Stream number of trajectory `index` of system `system_id`, so each trajectory draws its own
/// numbers whatever order (or thread) it is generated in ([`Stream::Trajectory`]).
pub fn trajectory_stream(system_id: u8, index: usize) -> u64 {
    Stream::Trajectory { system: system_id, index: index as u64 }.id()
}

/// Every random stream of a run, one documented layout for the whole project: the top byte of
/// the 64-bit ChaCha stream id names the purpose, the next byte the system, and the low 40 bits
/// the index within it. Streams of different purposes, systems or indices are therefore
/// distinct by construction, and every stream of a run shares the run's seed as its key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stream {
    /// Data trajectory `index` of a system (initial state, exploration and process noise).
    Trajectory {
        /// System id.
        system: u8,
        /// Trajectory index.
        index: u64,
    },
    /// Network initialisation of a training phase (0: phase 1 and the baselines).
    Init {
        /// Phase or baseline number.
        phase: u8,
    },
    /// Mini-batch shuffling of a training phase (1: phase 1 and the baselines, 2: phase 2).
    Shuffle {
        /// Phase number.
        phase: u8,
    },
    /// Link draws of the training data of a system (`which`: 0 all trajectories, 1 phase 2's).
    DataLink {
        /// System id.
        system: u8,
        /// Which data set.
        which: u64,
    },
    /// Closed-loop evaluation episode `index` of a system (initial state and process noise).
    Episode {
        /// System id.
        system: u8,
        /// Episode index.
        index: u64,
    },
    /// Link draws of closed-loop episode `index` of a system.
    EpisodeLink {
        /// System id.
        system: u8,
        /// Episode index.
        index: u64,
    },
}

impl Stream {
    /// Largest index a stream can carry (40 bits).
    pub const MAX_INDEX: u64 = (1 << 40) - 1;

    /// The ChaCha stream id.
    pub fn id(self) -> u64 {
        let pack = |purpose: u64, system: u8, index: u64| {
            debug_assert!(index <= Self::MAX_INDEX, "stream index {index} over 40 bits");
            (purpose << 56) | (u64::from(system) << 40) | (index & Self::MAX_INDEX)
        };
        match self {
            Stream::Trajectory { system, index } => pack(0, system, index),
            Stream::Init { phase } => pack(1, 0, u64::from(phase)),
            Stream::Shuffle { phase } => pack(2, 0, u64::from(phase)),
            Stream::DataLink { system, which } => pack(3, system, which),
            Stream::Episode { system, index } => pack(4, system, index),
            Stream::EpisodeLink { system, index } => pack(5, system, index),
        }
    }

    /// The generator of this stream of the run seeded with `seed`.
    pub fn rng(self, seed: u64) -> SimRng {
        stream_rng(seed, self.id())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = stream_rng(7, 1).random();
        let b: u64 = stream_rng(7, 1).random();
        let c: u64 = stream_rng(7, 2).random();
        let d: u64 = stream_rng(8, 1).random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
        assert_ne!(trajectory_stream(1, 0), trajectory_stream(2, 0));
    }

    #[test]
    fn streams_of_every_purpose_system_and_index_are_pairwise_distinct() {
        let mut ids = std::collections::HashSet::new();
        let mut n = 0;
        for system in [0u8, 1, 2, 5, 255] {
            for index in [0u64, 1, 2, 99, Stream::MAX_INDEX] {
                for s in [
                    Stream::Trajectory { system, index },
                    Stream::DataLink { system, which: index },
                    Stream::Episode { system, index },
                    Stream::EpisodeLink { system, index },
                ] {
                    ids.insert(s.id());
                    n += 1;
                }
            }
        }
        for phase in [0u8, 1, 2, 3] {
            ids.insert(Stream::Init { phase }.id());
            ids.insert(Stream::Shuffle { phase }.id());
            n += 2;
        }
        assert_eq!(ids.len(), n, "two streams share an id");
        // The user-defined plant (id 0) does not meet the training streams.
        assert_ne!(trajectory_stream(0, 0), Stream::Init { phase: 0 }.id());
        assert_ne!(trajectory_stream(0, 1), Stream::Shuffle { phase: 1 }.id());
    }
}
