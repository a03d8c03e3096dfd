//! Named seed streams: every random stream of a run is derived from the run's
//! one seed by a named [`SeedStream`], so that streams never collide and a
//! reader can see which randomness is which. The salts are the constants the
//! project used before the streams had names, so every figure is unchanged.

/// One named stream of randomness derived from a run's seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeedStream {
    /// What the stream drives.
    pub name: &'static str,
    salt: u64,
}

impl SeedStream {
    /// A stream with its salt.
    pub const fn new(name: &'static str, salt: u64) -> SeedStream {
        SeedStream { name, salt }
    }

    /// The stream's seed for the run seeded with `seed`.
    pub const fn of(&self, seed: u64) -> u64 {
        seed ^ self.salt
    }

    /// The seed of the `index`-th draw of this stream (a step, a call):
    /// decorrelated across indices by a SplitMix64 finaliser.
    pub const fn at(&self, seed: u64, index: u64) -> u64 {
        let mut z =
            self.of(seed).wrapping_add(index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// The stroke noise of a closed-loop rollout, per episode seed.
pub const ROLLOUT_NOISE: SeedStream =
    SeedStream::new("rollout stroke noise", 0x5DEE_CE66_D1CE_4E5B);
/// The training tasks sampled for the mean policy when N = all.
pub const MEAN_POLICY_TASKS: SeedStream = SeedStream::new("mean-policy tasks", 0xA5A5);
/// The trainer's stream of pretraining batches.
pub const TRAIN_DATA: SeedStream = SeedStream::new("training batches", 0xDA7A);
/// The weights of the pretext stage's head.
pub const PRETEXT_HEAD: SeedStream = SeedStream::new("pretext head weights", 0x9E7E);
/// The pretext stage's batches.
pub const PRETEXT_DATA: SeedStream = SeedStream::new("pretext batches", 0x9E7E_DA7A);
/// The trainer's dropout masks (one draw per optimiser step and micro-batch).
pub const DROPOUT: SeedStream = SeedStream::new("dropout masks", 0xD209_0A7C);
/// The trainer's exploration noise on played attempts (`explore.learned`;
/// one draw per optimiser step and micro-batch).
pub const EXPLORE_NOISE: SeedStream = SeedStream::new("learned exploration noise", 0xE8F1_0E5C);
/// The noise on a probing teacher's executed probes when the attempts draw
/// no exploration noise of their own (per episode reset seed and episode).
pub const PROBE_NOISE: SeedStream = SeedStream::new("probe noise", 0x960B_E5EE);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_keep_their_historical_seeds_and_differ_from_each_other() {
        assert_eq!(TRAIN_DATA.of(3), 3 ^ 0xDA7A);
        let all = [
            ROLLOUT_NOISE,
            MEAN_POLICY_TASKS,
            TRAIN_DATA,
            PRETEXT_HEAD,
            PRETEXT_DATA,
            DROPOUT,
            EXPLORE_NOISE,
            PROBE_NOISE,
        ];
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(a.of(0), b.of(0), "{} and {} collide", a.name, b.name);
            }
        }
        let draws: std::collections::BTreeSet<u64> = (0..1000).map(|i| DROPOUT.at(7, i)).collect();
        assert_eq!(draws.len(), 1000, "per-index seeds are distinct");
    }
}
