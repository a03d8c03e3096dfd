//! `DataCore`: the trainer's own training sequences, behind `icrl.data`: the
//! builder a `[data]` section describes
//! ([`icrl_env::pretraining::data_section::DataSection`]) drawing from the
//! stream a run of the given seed draws, batch after batch, as byte arrays
//! that numpy reads without a copy. The episodes a model plays (the attempts
//! context, on-policy trials) are played by a Python callable, step by step.

use icrl_env::pretraining::data_section::DataSection;
use icrl_env::pretraining::sequence::played_sequences;
use icrl_env::{Action, Batch, Context, Observation, SequenceBuilder, TrialPolicy, OBS_DIM};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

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
            if section.batch_size == 0 {
                return Err(value_error("data.batch_size must be at least 1"));
            }
            let builder = section.training_builder().map_err(env_error)?;
            Ok(DataCore { builder, rng: DataSection::training_stream(seed), section })
        })
    }

    /// Whether some episodes of each batch are played by the model being
    /// trained (the attempts context, or `trial_policy = "model"` with a
    /// share above 0): `next_batch` then needs a player.
    fn needs_player(&self) -> bool {
        let seq = &self.section.sequence;
        seq.context == Context::Attempts
            || (seq.trial_policy == TrialPolicy::Model
                && !played_sequences(self.section.batch_size, seq.model_trial_share).is_empty())
    }

    /// The next batch of `data.batch_size` sequences, with each episode's
    /// task key ([`icrl_env::Task::key`]). The episodes the model
    /// plays are played by `player(episode, step, sequences, images, steps)`
    /// (see `icrl.data.Sequences`), which returns the actions of the listed
    /// sequences as float32 bytes; `None` is refused when one is needed.
    #[pyo3(signature = (player=None))]
    fn next_batch<'py>(
        &mut self,
        py: Python<'py>,
        player: Option<Bound<'py, PyAny>>,
    ) -> PyResult<(FiveArrays<'py>, Vec<u64>)> {
        guarded(|| {
            let mut b =
                self.builder.build(self.section.batch_size, &mut self.rng).map_err(env_error)?;
            if self.needs_player() {
                let Some(player) = player else {
                    return Err(value_error(
                        "this [data] section has episodes played by the model being trained (the attempts context or trial_policy = \"model\"): pass a player",
                    ));
                };
                play(py, &self.builder, &self.section, &mut b, &player)?;
            }
            let bytes = |v: &[f32]| f32_bytes(py, v);
            let keys = b.setups.iter().map(|e| e.task.key()).collect();
            Ok((
                (
                    bytes(&b.images),
                    bytes(&b.steps),
                    bytes(&b.targets),
                    bytes(&b.mask),
                    bytes(&b.dynamics),
                ),
                keys,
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

/// Plays the batch's model-played episodes with the Python `player`, as the
/// trainer plays them with the model: the attempts context every episode in
/// order (those the probing teacher executes without asking), on-policy
/// trials the last episode of the first `round(share B)` sequences.
fn play(
    py: Python<'_>,
    builder: &SequenceBuilder,
    section: &DataSection,
    batch: &mut Batch,
    player: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let seq = &section.sequence;
    let (seqs, episodes): (Vec<usize>, Vec<usize>) = if seq.context == Context::Attempts {
        ((0..batch.batch).collect(), (0..batch.episodes).collect())
    } else {
        (played_sequences(batch.batch, seq.model_trial_share), vec![batch.episodes - 1])
    };
    let (k, h, s) = (batch.episodes, batch.horizon, batch.image_size);
    let images: Vec<f32> =
        seqs.iter().flat_map(|&b| batch.images[b * k * s * s..][..k * s * s].to_vec()).collect();
    let images = f32_bytes(py, &images);
    let listed = seqs.clone();
    for e in episodes {
        if builder.teacher_plays(e) {
            // Executed by the teacher whatever is answered: nothing to ask.
            let mut unread = |_t: usize, obs: &[Observation]| -> icrl_env::Result<Vec<Action>> {
                Ok(vec![Action::default(); obs.len()])
            };
            builder.replay_episode(batch, &seqs, e, &mut unread).map_err(env_error)?;
            continue;
        }
        // The tokens the player may read: the episodes before `e` as played,
        // then this episode's, step by step; nothing of the builder's own
        // (expert) tokens of episode `e` or later.
        let per_seq = k * (h + 1) * OBS_DIM;
        let mut tokens = vec![0.0f32; seqs.len() * per_seq];
        for (i, &b) in seqs.iter().enumerate() {
            let n = e * (h + 1) * OBS_DIM;
            tokens[i * per_seq..][..n].copy_from_slice(&batch.steps[b * per_seq..][..n]);
        }
        let mut raised: Option<PyErr> = None;
        let mut act = |t: usize, obs: &[Observation]| -> icrl_env::Result<Vec<Action>> {
            for (i, o) in obs.iter().enumerate() {
                let at = i * per_seq + (e * (h + 1) + t) * OBS_DIM;
                tokens[at..at + OBS_DIM].copy_from_slice(&o.to_features());
            }
            let answer = player
                .call1((e, t, listed.clone(), images.clone(), f32_bytes(py, &tokens)))
                .and_then(|a| a.cast_into::<PyBytes>().map_err(PyErr::from))
                .and_then(|a| actions_of(a.as_bytes(), obs.len()));
            answer.map_err(|err| {
                raised = Some(err);
                icrl_env::Error::Policy("the player raised".into())
            })
        };
        let played = if seq.context == Context::Attempts {
            builder.replay_episode(batch, &seqs, e, &mut act)
        } else {
            builder.replay_trials(batch, &seqs, &mut act)
        };
        if let Some(err) = raised {
            return Err(err);
        }
        played.map_err(env_error)?;
    }
    Ok(())
}

/// `n` actions from the float32 bytes of an `(n, 3)` array, refused unless
/// every value is finite.
fn actions_of(bytes: &[u8], n: usize) -> PyResult<Vec<Action>> {
    if bytes.len() != n * 3 * 4 {
        return Err(value_error(format!(
            "the player returned {} bytes, not the {} of {n} actions (x, y, lift) as float32",
            bytes.len(),
            n * 3 * 4
        )));
    }
    let v: Vec<f32> =
        bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(value_error(format!(
            "the player returned a non-finite value {} for sequence {} (an action's {})",
            v[i],
            i / 3,
            ["x", "y", "lift"][i % 3]
        )));
    }
    Ok(v.chunks_exact(3).map(|a| Action { x: a[0], y: a[1], lift: a[2] }).collect())
}
