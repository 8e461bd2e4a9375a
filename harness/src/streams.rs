//! Deterministic random streams for common random numbers (docs/spec.md §5): every draw of a rollout comes
//! from a ChaCha20 stream fixed by the cell's stream key, the seed index and the draw's purpose,
//! never by the solver, so every solver of a cell sees the same truth and the same noise.

use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use serde::{Deserialize, Serialize};

/// Index of a rollout within a cell, `0..S`; it fixes the truth and every noise draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Seed(pub u32);

impl std::fmt::Display for Seed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

/// What a stream is used for. Separate streams keep a solver's planner draws from shifting the
/// plant's noise, and the observation noise from depending on the state dimension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Purpose {
    Truth = 0,
    ProcessNoise = 1,
    ObservationNoise = 2,
    Planner = 3,
}

const PURPOSES: u64 = 4;

/// The name that fixes a cell's random numbers, with its FNV-1a 64 hash.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamKey {
    name: String,
    hash: u64,
}

impl StreamKey {
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            hash: fnv1a64(name.as_bytes()),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// `ChaCha20Rng::seed_from_u64(fnv1a64(key))` on stream `4·seed + purpose`: one generator
    /// per key, and 2⁶⁴ independent streams of it indexed by seed and purpose.
    pub fn rng(&self, seed: Seed, purpose: Purpose) -> ChaCha20Rng {
        let mut rng = ChaCha20Rng::seed_from_u64(self.hash);
        rng.set_stream(u64::from(seed.0) * PURPOSES + purpose as u64);
        rng
    }
}

/// The four streams of one seed.
pub struct SeedStreams {
    pub truth: ChaCha20Rng,
    pub process_noise: ChaCha20Rng,
    pub observation_noise: ChaCha20Rng,
    pub planner: ChaCha20Rng,
}

impl SeedStreams {
    pub fn new(key: &StreamKey, seed: Seed) -> Self {
        Self {
            truth: key.rng(seed, Purpose::Truth),
            process_noise: key.rng(seed, Purpose::ProcessNoise),
            observation_noise: key.rng(seed, Purpose::ObservationNoise),
            planner: key.rng(seed, Purpose::Planner),
        }
    }
}

/// FNV-1a, 64 bits: fixed by its published constants, so keys hash alike on every platform and
/// Rust version (unlike `std`'s hasher). Also the checksum and fingerprint of per-seed files.
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    bytes.iter().fold(OFFSET_BASIS, |hash, byte| {
        (hash ^ u64::from(*byte)).wrapping_mul(PRIME)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    #[test]
    fn fnv1a64_matches_published_test_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn streams_differ_by_key_seed_and_purpose_and_repeat_exactly() {
        let key = StreamKey::new("cartpole-full");
        let first = |key: &StreamKey, seed, purpose| key.rng(Seed(seed), purpose).next_u64();
        let reference = first(&key, 3, Purpose::ProcessNoise);
        assert_eq!(reference, first(&key, 3, Purpose::ProcessNoise));
        assert_ne!(reference, first(&key, 3, Purpose::ObservationNoise));
        assert_ne!(reference, first(&key, 4, Purpose::ProcessNoise));
        assert_ne!(
            reference,
            first(&StreamKey::new("aircraft-full"), 3, Purpose::ProcessNoise)
        );
    }
}
