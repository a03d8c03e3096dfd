//! Task pools: N tasks drawn from a seed (or a fresh task every time), and the
//! pairing of a sequence's episodes (DESIGN section 2, "Task diversity").

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::corpus::{Corpus, Split};
use crate::error::{Error, Result};
use crate::world::task::{AugmentConfig, Task};

/// The number N of pretraining tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoolSize {
    /// A fixed list of N tasks.
    Finite(usize),
    /// A fresh task for every sequence.
    All,
}

impl std::str::FromStr for PoolSize {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        if s == "all" {
            return Ok(PoolSize::All);
        }
        match s.parse::<usize>() {
            Ok(0) => {
                Err(Error::Config("the number of tasks N must be at least 1 (or \"all\")".into()))
            }
            Ok(n) => Ok(PoolSize::Finite(n)),
            Err(_) => {
                Err(Error::Config(format!("N must be a positive number or \"all\", got {s:?}")))
            }
        }
    }
}

impl std::fmt::Display for PoolSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PoolSize::Finite(n) => write!(f, "{n}"),
            PoolSize::All => f.write_str("all"),
        }
    }
}

impl Serialize for PoolSize {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            PoolSize::Finite(n) => s.serialize_u64(*n as u64),
            PoolSize::All => s.serialize_str("all"),
        }
    }
}

impl<'de> Deserialize<'de> for PoolSize {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Repr {
            N(u64),
            S(String),
        }
        match Repr::deserialize(d)? {
            Repr::N(0) => Err(serde::de::Error::custom(
                "the number of tasks N must be at least 1 (or \"all\")",
            )),
            Repr::N(n) => Ok(PoolSize::Finite(n as usize)),
            Repr::S(s) => s.parse().map_err(serde::de::Error::custom),
        }
    }
}

/// How a sequence's later episodes relate to its first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pairing {
    /// Every episode repeats the drawing and dynamics (image noise drawn anew).
    #[default]
    Same,
    /// Later episodes are another drawer's drawing of the same character, with the
    /// same dynamics.
    Cross,
    /// Later episodes are drawings of other characters (each drawn anew from the
    /// split), with the same dynamics: copying the demonstration is useless,
    /// only what it reveals about the dynamics helps.
    Transfer,
}

impl std::fmt::Display for Pairing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Pairing::Same => "same",
            Pairing::Cross => "cross",
            Pairing::Transfer => "transfer",
        })
    }
}

impl std::str::FromStr for Pairing {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "same" => Ok(Pairing::Same),
            "cross" => Ok(Pairing::Cross),
            "transfer" => Ok(Pairing::Transfer),
            _ => Err(Error::Config(format!("pairing must be same, cross or transfer, got {s:?}"))),
        }
    }
}

/// Draws tasks of one split: from a fixed pool of N, or fresh each time.
#[derive(Debug, Clone)]
pub struct TaskSampler {
    corpus: Arc<Corpus>,
    split: Split,
    augment: AugmentConfig,
    pool: Option<Vec<Task>>,
}

impl TaskSampler {
    /// A sampler over `split`. With `PoolSize::Finite(n)` the pool is the fixed
    /// list drawn from `seed`: distinct drawings while `n` is at most the split
    /// size, then the drawings again with fresh dynamics.
    pub fn new(
        corpus: Arc<Corpus>,
        split: Split,
        size: PoolSize,
        seed: u64,
        augment: AugmentConfig,
    ) -> Result<Self> {
        augment.validate()?;
        let pool = match size {
            PoolSize::All => None,
            PoolSize::Finite(0) => {
                return Err(Error::Config("the number of tasks N must be at least 1".into()))
            }
            PoolSize::Finite(n) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let ids = corpus.shuffled_drawings(split, n, &mut rng);
                Some(
                    ids.into_iter()
                        .map(|id| {
                            Task::new(id, corpus.resampled(id)?, augment.sample_dynamics(&mut rng))
                        })
                        .collect::<Result<Vec<_>>>()?,
                )
            }
        };
        Ok(TaskSampler { corpus, split, augment, pool })
    }

    /// The data source.
    pub fn corpus(&self) -> &Arc<Corpus> {
        &self.corpus
    }

    /// The split this sampler draws from.
    pub fn split(&self) -> Split {
        self.split
    }

    /// The augmentations.
    pub fn augment(&self) -> &AugmentConfig {
        &self.augment
    }

    /// The fixed pool, when N is finite.
    pub fn pool(&self) -> Option<&[Task]> {
        self.pool.as_deref()
    }

    /// A task never seen before: a random drawing of the split with fresh dynamics.
    pub fn fresh_task(&self, rng: &mut impl Rng) -> Result<Task> {
        let id = self.corpus.random_drawing(self.split, rng);
        Task::new(id, self.corpus.resampled(id)?, self.augment.sample_dynamics(rng))
    }

    /// A task: uniform over the pool, or fresh when N = all.
    pub fn sample(&self, rng: &mut impl Rng) -> Result<Task> {
        match &self.pool {
            Some(p) => Ok(p[rng.gen_range(0..p.len())].clone()),
            None => self.fresh_task(rng),
        }
    }

    /// The tasks of a sequence's `episodes` episodes, starting with `task`.
    pub fn episode_tasks(
        &self,
        task: &Task,
        pairing: Pairing,
        episodes: usize,
        rng: &mut impl Rng,
    ) -> Result<Vec<Task>> {
        let mut out = Vec::with_capacity(episodes);
        out.push(task.clone());
        for _ in 1..episodes {
            out.push(match pairing {
                Pairing::Same => task.clone(),
                Pairing::Cross => {
                    let id = self.corpus.other_drawing(task.id, rng);
                    task.with_target(id, self.corpus.resampled(id)?)
                }
                Pairing::Transfer => {
                    let id = self
                        .corpus
                        .drawing_of_another_character(self.split, task.id, rng)
                        .ok_or_else(|| Error::Config(format!("the transfer pairing needs a {:?} split of at least two characters", self.split)))?;
                    task.with_target(id, self.corpus.resampled(id)?)
                }
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::SyntheticConfig;

    fn corpus() -> Arc<Corpus> {
        Arc::new(Corpus::synthetic(SyntheticConfig::default(), 50).unwrap())
    }

    #[test]
    fn pools_are_fixed_by_their_seed() {
        let a = TaskSampler::new(
            corpus(),
            Split::Train,
            PoolSize::Finite(16),
            5,
            AugmentConfig::default(),
        )
        .unwrap();
        let b = TaskSampler::new(
            corpus(),
            Split::Train,
            PoolSize::Finite(16),
            5,
            AugmentConfig::default(),
        )
        .unwrap();
        let c = TaskSampler::new(
            corpus(),
            Split::Train,
            PoolSize::Finite(16),
            6,
            AugmentConfig::default(),
        )
        .unwrap();
        assert_eq!(a.pool().unwrap(), b.pool().unwrap());
        assert_ne!(a.pool().unwrap(), c.pool().unwrap());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..50 {
            let t = a.sample(&mut rng).unwrap();
            assert!(a.pool().unwrap().contains(&t));
        }
    }

    #[test]
    fn pool_size_parses_and_rejects_zero() {
        assert_eq!("all".parse::<PoolSize>().unwrap(), PoolSize::All);
        assert_eq!("16".parse::<PoolSize>().unwrap(), PoolSize::Finite(16));
        assert!("0".parse::<PoolSize>().is_err());
        assert!("x".parse::<PoolSize>().is_err());
        assert!(serde_json::from_str::<PoolSize>("0").is_err());
        assert_eq!(serde_json::from_str::<PoolSize>("\"all\"").unwrap(), PoolSize::All);
        assert!(TaskSampler::new(
            corpus(),
            Split::Train,
            PoolSize::Finite(0),
            0,
            AugmentConfig::default()
        )
        .is_err());
    }

    #[test]
    fn cross_pairing_keeps_dynamics_and_character() {
        let s = TaskSampler::new(corpus(), Split::Test, PoolSize::All, 0, AugmentConfig::default())
            .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let t = s.sample(&mut rng).unwrap();
        let eps = s.episode_tasks(&t, Pairing::Cross, 2, &mut rng).unwrap();
        assert_eq!(eps[1].dynamics, t.dynamics);
        assert_ne!(eps[1].target, t.target);
        match (eps[0].id, eps[1].id) {
            (
                crate::world::task::DrawingId::Synthetic(a),
                crate::world::task::DrawingId::Synthetic(b),
            ) => {
                assert_eq!(a.seed, b.seed);
                assert_ne!(a.drawer, b.drawer);
                assert!(a.seed >= crate::data::synthetic::TEST_SEED_START);
            }
            other => panic!("{other:?}"),
        }
        let same = s.episode_tasks(&t, Pairing::Same, 3, &mut rng).unwrap();
        assert!(same.iter().all(|x| x == &t));
    }

    #[test]
    fn transfer_keeps_the_dynamics_and_changes_the_character() {
        let s = TaskSampler::new(corpus(), Split::Test, PoolSize::All, 0, AugmentConfig::default())
            .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let t = s.sample(&mut rng).unwrap();
            let eps = s.episode_tasks(&t, Pairing::Transfer, 3, &mut rng).unwrap();
            assert_eq!(eps[0], t);
            for e in &eps[1..] {
                assert_eq!(e.dynamics, t.dynamics, "the same hidden dynamics");
                assert!(!s.corpus().sibling_drawings(t.id).contains(&e.id), "another character");
            }
        }
        assert_eq!("transfer".parse::<Pairing>().unwrap(), Pairing::Transfer);
        assert_eq!(Pairing::Transfer.to_string(), "transfer");
    }
}
