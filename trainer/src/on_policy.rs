//! On-policy trials (`data.sequence.trial_policy = "model"`): before a
//! training step the model being trained plays the trial episode of a share
//! of the batch's sequences itself, closed loop, with the current weights and
//! no gradient; the trial's targets are the expert's actions, the points its
//! rewards measure ([`icrl_env::SequenceBuilder::replay_trials`]).
//!
//! The teacher-forced objective on such a trial is the squared distance of
//! each action to the point the step's reward measures, on the histories the
//! model's own actions produce: its optimum is the best guess given what the
//! model's own actions and rewards have revealed so far, which is what a
//! search by reward needs (docs/RESULTS.md, "Is the goal reachable?"). The
//! effect of an action on the later inputs is not differentiated.

use candle_core::{Device, Tensor};
use icrl_env::{Action, Batch, Observation, SequenceBuilder, OBS_DIM};

use crate::error::Result;
use crate::model::{IcrlModel, KvCache};

/// The sequences whose trials the model plays: the first `round(share B)`.
pub fn played_sequences(batch: usize, share: f32) -> Vec<usize> {
    let n = ((share.clamp(0.0, 1.0) * batch as f32).round() as usize).min(batch);
    (0..n).collect()
}

/// Plays the trials of the first `round(share B)` sequences of `batch` with
/// `model` (see the module docs); the batch then trains as usual.
pub fn play_trials(
    model: &IcrlModel,
    builder: &SequenceBuilder,
    batch: &mut Batch,
    share: f32,
) -> Result<()> {
    let seqs = played_sequences(batch.batch, share);
    if seqs.is_empty() {
        return Ok(());
    }
    let dev = model.device().clone();
    let mut cache = prefix_cache(model, batch, seqs.len(), &dev)?;
    let n = seqs.len();
    let mut act = |_t: usize, obs: &[Observation]| -> icrl_env::Result<Vec<Action>> {
        let mut step = || -> candle_core::Result<Vec<Action>> {
            let features: Vec<f32> = obs.iter().flat_map(|o| o.to_features()).collect();
            let emb = model.embed_steps(&Tensor::from_vec(features, (n, 1, OBS_DIM), &dev)?)?;
            let (out, present) = model.decode(&emb, Some(&cache), false)?;
            cache = present;
            let v: Vec<f32> = out.flatten_all()?.to_vec1()?;
            Ok(v.chunks_exact(3).map(|a| Action { x: a[0], y: a[1], lift: a[2] }).collect())
        };
        step().map_err(|e| {
            icrl_env::Error::Policy(format!("the model playing a training trial: {e}"))
        })
    };
    builder.replay_trials(batch, &seqs, &mut act)?;
    Ok(())
}

/// The cache after the first `n` sequences' tokens up to and including the
/// trial's image tokens (the demonstrations as the batch holds them).
fn prefix_cache(model: &IcrlModel, b: &Batch, n: usize, dev: &Device) -> Result<KvCache> {
    let (k, h, s) = (b.episodes, b.horizon, b.image_size);
    let images = Tensor::from_slice(&b.images[..n * k * s * s], (n, k, s, s), dev)?;
    let steps =
        Tensor::from_slice(&b.steps[..n * k * (h + 1) * OBS_DIM], (n, k, h + 1, OBS_DIM), dev)?;
    let dynamics = if model.reads_dynamics() {
        Some(Tensor::from_slice(
            &b.dynamics[..n * k * icrl_env::DYNAMICS_DIM],
            (n, k, icrl_env::DYNAMICS_DIM),
            dev,
        )?)
    } else {
        None
    };
    let p = model.image_tokens();
    let tokens = model.sequence_tokens(&images, &steps, dynamics.as_ref())?; // (n, K (P + H + 1), C)
    let prefix = tokens.narrow(1, 0, (k - 1) * (p + h + 1) + p)?.detach();
    let (_, cache) = model.decode(&prefix, None, false)?;
    Ok(cache.into_iter().map(|(kk, vv)| (kk.detach(), vv.detach())).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_share_picks_the_first_sequences() {
        assert_eq!(played_sequences(32, 1.0).len(), 32);
        assert_eq!(played_sequences(32, 0.5), (0..16).collect::<Vec<_>>());
        assert!(played_sequences(32, 0.0).is_empty());
        assert_eq!(played_sequences(3, 0.5).len(), 2, "rounded");
    }
}
