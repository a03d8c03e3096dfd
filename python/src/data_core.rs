//! `DataCore`: the trainer's own training sequences, behind `icrl.data`: the
//! builder a `[data]` section describes
//! ([`icrl_env::pretraining::data_section::DataSection`]) drawing from the
//! stream a run of the given seed draws, batch after batch, as byte arrays
//! that numpy reads without a copy.

use icrl_env::pretraining::data_section::DataSection;
use icrl_env::{Context, SequenceBuilder, TrialPolicy};
use pyo3::prelude::*;

use crate::errors::{env_error, guarded, value_error};
use crate::numpy_bytes::{f32_bytes, FiveArrays};

/// A seeded stream of training batches.
#[pyclass(module = "icrl._icrl", unsendable)]
pub struct DataCore {
    builder: SequenceBuilder,
    rng: rand_chacha::ChaCha8Rng,
    section: DataSection,
}

#[pymethods]
impl DataCore {
    /// The stream of `data_json` (a `[data]` section as JSON; every key is
    /// optional, as in a training config) for a run of seed `seed`.
    #[new]
    fn new(data_json: &str, seed: u64) -> PyResult<Self> {
        guarded(|| {
            let section: DataSection = serde_json::from_str(data_json)
                .map_err(|e| value_error(format!("the [data] section: {e}")))?;
            let seq = &section.sequence;
            if seq.context == Context::Attempts || seq.trial_policy == TrialPolicy::Model {
                return Err(value_error(
                    "the attempts context and trial_policy = \"model\" are played by the model being trained, before each step: the builder alone does not complete them, so icrl.data does not yield them",
                ));
            }
            if section.batch_size == 0 {
                return Err(value_error("data.batch_size must be at least 1"));
            }
            let builder = section.training_builder().map_err(env_error)?;
            Ok(DataCore { builder, rng: DataSection::training_stream(seed), section })
        })
    }

    /// The next batch of `data.batch_size` sequences.
    fn next_batch<'py>(&mut self, py: Python<'py>) -> PyResult<FiveArrays<'py>> {
        guarded(|| {
            let b =
                self.builder.build(self.section.batch_size, &mut self.rng).map_err(env_error)?;
            let bytes = |v: &[f32]| f32_bytes(py, v);
            Ok((
                bytes(&b.images),
                bytes(&b.steps),
                bytes(&b.targets),
                bytes(&b.mask),
                bytes(&b.dynamics),
            ))
        })
    }

    /// `(batch, episodes, horizon, image size, dynamics features)`.
    fn shape(&self) -> (usize, usize, usize, usize, usize) {
        let s = &self.section;
        (s.batch_size, s.sequence.episodes, s.env.horizon, s.env.image_size, icrl_env::DYNAMICS_DIM)
    }

    /// The resolved section as JSON (every default filled in).
    fn section_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.section).map_err(|e| value_error(e.to_string()))
    }
}
