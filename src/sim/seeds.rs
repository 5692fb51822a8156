//! Seed streams. Every random draw in the project comes from a generator seeded here, so an
//! episode is a pure function of (config, seed) and runs in parallel give the same results as
//! serial ones.
//!
//! Each purpose (training environments, validation, test episodes, predictor data) has its own
//! tag mixed into the seed, so the streams are disjoint: test episode `i` never replays a
//! training episode, whatever base seeds the user picks.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a seed is for; the tag keeps streams of different purposes apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeedPurpose {
    Train,
    Validation,
    Test,
    PredictorData,
}

impl SeedPurpose {
    fn tag(self) -> u64 {
        match self {
            SeedPurpose::Train => 0x7472_6169_6e00_0001,
            SeedPurpose::Validation => 0x7661_6c69_6400_0002,
            SeedPurpose::Test => 0x7465_7374_0000_0003,
            SeedPurpose::PredictorData => 0x7072_6564_0000_0004,
        }
    }
}

/// SplitMix64 finaliser: a bijective 64-bit mix, so distinct inputs give distinct outputs.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed of episode `index` of the stream (`purpose`, `base`).
pub fn episode_seed(purpose: SeedPurpose, base: u64, index: u64) -> u64 {
    mix64(mix64(purpose.tag() ^ mix64(base)) ^ index)
}

/// Stream of an episode's sensor-noise generator (the noisy scenario): above the world's
/// streams (0 for the scenario, 1 + slot for each human, at most 1,000 humans), so noise draws
/// leave the crowd of the episode unchanged.
pub const SENSOR_NOISE_STREAM: u64 = 1 << 40;

/// A portable, seedable generator (ChaCha8: same output on every platform and version).
pub fn rng_from(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn streams_of_different_purposes_do_not_share_seeds() {
        let mut seen = HashSet::new();
        for purpose in [
            SeedPurpose::Train,
            SeedPurpose::Validation,
            SeedPurpose::Test,
            SeedPurpose::PredictorData,
        ] {
            for i in 0..2000 {
                assert!(seen.insert(episode_seed(purpose, 425, i)), "duplicate seed");
            }
        }
    }

    /// The seeds are pinned to values computed outside this code (SplitMix64's published
    /// first output for state 0, and the same mix written out in Python), so a changed mix or
    /// tag, which would silently change every test episode, fails here.
    #[test]
    fn episode_seeds_are_pinned_to_independently_computed_values() {
        assert_eq!(mix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(episode_seed(SeedPurpose::Test, 1, 7), 0x14FB_E551_DB8D_9B72);
        assert_eq!(episode_seed(SeedPurpose::Test, 2, 7), 0xA350_D3A2_CE32_A6F4);
        assert_eq!(episode_seed(SeedPurpose::Test, 0, 0), 0xE6A5_35CC_7483_9E2C);
    }
}
