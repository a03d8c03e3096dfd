//! The `[data]` section of a training config: what a model is trained on
//! (the drawing source, the task pool, the environment, the sequences and
//! the batch size). It lives here, beside the sequence builder it
//! configures, so that the trainer and the Python package's data API
//! (`icrl.data`) read one and the same section.

use serde::{Deserialize, Serialize};

use crate::data::corpus::DataConfig;
use crate::pretraining::sequence::SequenceConfig;
use crate::tasks::task_sampler::PoolSize;
use crate::world::stroke_env::EnvConfig;

/// What the model is trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DataSection {
    /// The drawing source and split.
    pub corpus: DataConfig,
    /// Number of pretraining tasks N (a number or "all"). Default "all".
    pub n: PoolSize,
    /// Seed of the task pool. Default 0.
    pub pool_seed: u64,
    /// Environment settings (horizon, image size, augmentations).
    pub env: EnvConfig,
    /// Episodes per sequence and pairing.
    pub sequence: SequenceConfig,
    /// Sequences per micro-batch. Default 32.
    pub batch_size: usize,
    /// Batches prepared ahead by the background data thread. Default 4.
    pub prefetch: usize,
}

impl Default for DataSection {
    fn default() -> Self {
        Self {
            corpus: DataConfig::default(),
            n: PoolSize::All,
            pool_seed: 0,
            env: EnvConfig::default(),
            // tiny.toml's: extra noise on executed actions against closed-loop drift.
            sequence: SequenceConfig { input_noise_max: 0.1, ..SequenceConfig::default() },
            batch_size: 32,
            prefetch: 4,
        }
    }
}

impl DataSection {
    /// The builder of the training sequences this section describes: the
    /// corpus, the training pool of `n` tasks drawn with `pool_seed`, the
    /// environment and the sequence settings, as the trainer builds it.
    pub fn training_builder(
        &self,
    ) -> crate::error::Result<crate::pretraining::sequence::SequenceBuilder> {
        let corpus = crate::data::corpus::Corpus::from_config(&self.corpus, self.env.horizon)?;
        self.training_builder_on(std::sync::Arc::new(corpus))
    }

    /// [`DataSection::training_builder`] on a corpus already read (it must
    /// be this section's).
    pub fn training_builder_on(
        &self,
        corpus: std::sync::Arc<crate::data::corpus::Corpus>,
    ) -> crate::error::Result<crate::pretraining::sequence::SequenceBuilder> {
        let train = crate::tasks::task_sampler::TaskSampler::new(
            corpus,
            crate::data::corpus::Split::Train,
            self.n,
            self.pool_seed,
            self.env.augment.clone(),
        )?;
        crate::pretraining::sequence::SequenceBuilder::new(
            train,
            self.env.clone(),
            self.sequence.clone(),
        )
    }

    /// The random stream a run of seed `seed` draws its training batches
    /// from, batch after batch ([`crate::pretraining::sequence::SequenceBuilder::build`]).
    pub fn training_stream(seed: u64) -> rand_chacha::ChaCha8Rng {
        use rand::SeedableRng;
        rand_chacha::ChaCha8Rng::seed_from_u64(crate::world::seed::TRAIN_DATA.of(seed))
    }
}
