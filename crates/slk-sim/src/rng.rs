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
/// numbers whatever order (or thread) it is generated in.
pub fn trajectory_stream(system_id: u8, index: usize) -> u64 {
    (u64::from(system_id) << 40) | index as u64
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
}
