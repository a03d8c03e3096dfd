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
//!
//! The attempts context ([`play_attempts`]) plays every episode this way, in
//! order, so that each attempt learns from the attempts and rewards before it.

use candle_core::{Device, Tensor};
use icrl_env::{Action, Batch, Observation, SequenceBuilder, OBS_DIM};

use crate::error::Result;
use crate::model::{IcrlModel, KvCache};
use crate::player::Player;

/// Plays the trials of the first `round(share B)` sequences of `batch` with
/// `model` (see the module docs); the batch then trains as usual. On the CPU
/// with the linear head the [`Player`] decodes (the demonstrations read in
/// one pass, then a token a step), elsewhere candle's ops.
pub fn play_trials(
    model: &IcrlModel,
    builder: &SequenceBuilder,
    batch: &mut Batch,
    share: f32,
) -> Result<()> {
    let seqs = icrl_env::pretraining::sequence::played_sequences(batch.batch, share);
    if seqs.is_empty() {
        return Ok(());
    }
    let dev = model.device().clone();
    let n = seqs.len();
    if dev.is_cpu() && model.config().action_bins == 0 {
        // The host player: the prefix read in one pass, then a token a step.
        let (prefix, len) = prefix_tokens(model, batch, n, &dev)?;
        let mut player = Player::new(model, n, len + batch.horizon + 1)?;
        player.prefill(&prefix, len)?;
        let mut act = |_t: usize, obs: &[Observation]| -> icrl_env::Result<Vec<Action>> {
            let features: Vec<f32> = obs.iter().flat_map(|o| o.to_features()).collect();
            let x = player.embed_steps(&features);
            let v = player.step(&x).map_err(|e| {
                icrl_env::Error::Policy(format!("the model playing a training trial: {e}"))
            })?;
            Ok(to_actions(v))
        };
        builder.replay_trials(batch, &seqs, &mut act)?;
        return Ok(());
    }
    let mut cache = prefix_cache(model, batch, n, &dev)?;
    let mut act = |_t: usize, obs: &[Observation]| -> icrl_env::Result<Vec<Action>> {
        let mut step = || -> candle_core::Result<Vec<Action>> {
            let features: Vec<f32> = obs.iter().flat_map(|o| o.to_features()).collect();
            let emb = model.embed_steps(&Tensor::from_vec(features, (n, 1, OBS_DIM), &dev)?)?;
            let (out, present) = model.decode(&emb, Some(&cache), false)?;
            cache = present;
            let v: Vec<f32> = out.flatten_all()?.to_vec1()?;
            Ok(to_actions(v))
        };
        step().map_err(|e| {
            icrl_env::Error::Policy(format!("the model playing a training trial: {e}"))
        })
    };
    builder.replay_trials(batch, &seqs, &mut act)?;
    Ok(())
}

/// Plays every episode of every sequence of `batch` with `model`, in order
/// (the attempts context, `data.sequence.context = "attempts"`): episode `e`
/// is played closed loop after the model has read episodes `1..e` as they were
/// played, with their rewards; the targets of every episode are the expert's
/// points ([`icrl_env::SequenceBuilder::replay_episode`], which also adds the
/// exploration noise). One KV cache runs through the whole sequence, so a
/// step costs one token's decode for the whole batch; on the CPU with the
/// linear head the [`Player`] decodes (host buffers, a cache written in
/// place), elsewhere candle's ops.
///
/// Returns the episodes' image tokens `(B, K, P, C)` it encoded, with their
/// graph: the batch's images are not changed by playing, so the loss reads
/// them ([`IcrlModel::objective_on`]) instead of encoding them again.
pub fn play_attempts(
    model: &IcrlModel,
    builder: &SequenceBuilder,
    batch: &mut Batch,
) -> Result<Tensor> {
    let (n, k, h, s) = (batch.batch, batch.episodes, batch.horizon, batch.image_size);
    let dev = model.device().clone();
    // Every episode's image tokens at once: (n, K, P, C).
    let images = Tensor::from_slice(&batch.images[..n * k * s * s], (n, k, s, s), &dev)?;
    let dynamics = if model.reads_dynamics() {
        Some(crate::batch_stream::dynamics_tensor(batch, &dev)?)
    } else {
        None
    };
    let (p, c) = (model.image_tokens(), model.config().n_embd);
    if n == 0 || k == 0 {
        // Nothing to play, and no image for the encoder.
        return Ok(Tensor::zeros((n, k, p, c), candle_core::DType::F32, &dev)?);
    }
    let tokens = model.episode_image_tokens(&images, dynamics.as_ref())?;
    let seqs: Vec<usize> = (0..n).collect();
    let img = tokens.detach();
    let end_features = |batch: &Batch, e: usize| -> Vec<f32> {
        (0..n)
            .flat_map(|b| {
                let at = ((b * k + e) * (h + 1) + h) * OBS_DIM;
                batch.steps[at..at + OBS_DIM].to_vec()
            })
            .collect()
    };
    let policy_err = |e: candle_core::Error| {
        icrl_env::Error::Policy(format!("the model playing a training attempt: {e}"))
    };
    if dev.is_cpu() && model.config().action_bins == 0 {
        // The host player: weights read once, the cache written in place.
        let img: Vec<f32> = img.flatten_all()?.to_vec1()?; // (n, K, P, C)
        let mut player = Player::new(model, n, k * (h + 1 + p))?;
        for e in 0..k {
            if builder.teacher_plays(e) {
                // The teacher's actions do not depend on the model's: the
                // episode is played without it, then read in one pass (the
                // previous END, the image tokens, the H step tokens).
                let mut unread =
                    |_t: usize, obs: &[Observation]| -> icrl_env::Result<Vec<Action>> {
                        Ok(vec![Action::default(); obs.len()])
                    };
                builder.replay_episode(batch, &seqs, e, &mut unread)?;
                let first = if e > 0 { 0 } else { 1 };
                let per = (h + 1 + p) - first;
                let mut x = Vec::with_capacity(n * per * c);
                for b in 0..n {
                    let at = (b * k + e) * (h + 1) * OBS_DIM;
                    if e > 0 {
                        let end = ((b * k + e - 1) * (h + 1) + h) * OBS_DIM;
                        x.extend(player.embed_rows(&batch.steps[end..end + OBS_DIM], 1));
                    }
                    x.extend_from_slice(&img[(b * k + e) * p * c..][..p * c]);
                    x.extend(player.embed_rows(&batch.steps[at..at + h * OBS_DIM], h));
                }
                player.prefill(&x, per)?;
                continue;
            }
            // The previous END and the image tokens, whose predictions no
            // one reads, in one pass.
            let ends =
                if e > 0 { player.embed_steps(&end_features(batch, e - 1)) } else { Vec::new() };
            let first = usize::from(e > 0);
            let mut x = Vec::with_capacity(n * (first + p) * c);
            for b in 0..n {
                if e > 0 {
                    x.extend_from_slice(&ends[b * c..(b + 1) * c]);
                }
                x.extend_from_slice(&img[(b * k + e) * p * c..][..p * c]);
            }
            player.prefill(&x, first + p)?;
            let mut act = |_t: usize, obs: &[Observation]| -> icrl_env::Result<Vec<Action>> {
                let features: Vec<f32> = obs.iter().flat_map(|o| o.to_features()).collect();
                let x = player.embed_steps(&features);
                Ok(to_actions(player.step(&x).map_err(policy_err)?))
            };
            builder.replay_episode(batch, &seqs, e, &mut act)?;
        }
        return Ok(tokens);
    }
    let mut cache: Option<KvCache> = None;
    for e in 0..k {
        // The previous episode's END token (as played), then this episode's image.
        let mut prefix = img.narrow(1, e, 1)?.squeeze(1)?; // (n, P, C)
        if e > 0 {
            let ends = end_features(batch, e - 1);
            let end = model.embed_steps(&Tensor::from_vec(ends, (n, 1, OBS_DIM), &dev)?)?;
            prefix = Tensor::cat(&[end, prefix], 1)?;
        }
        let (_, present) = model.decode(&prefix, cache.as_ref(), false)?;
        cache = Some(present);
        let mut act = |_t: usize, obs: &[Observation]| -> icrl_env::Result<Vec<Action>> {
            let mut step = || -> candle_core::Result<Vec<Action>> {
                let features: Vec<f32> = obs.iter().flat_map(|o| o.to_features()).collect();
                let emb = model.embed_steps(&Tensor::from_vec(features, (n, 1, OBS_DIM), &dev)?)?;
                let (out, present) = model.decode(&emb, cache.as_ref(), false)?;
                cache = Some(present);
                Ok(to_actions(out.flatten_all()?.to_vec1()?))
            };
            step().map_err(policy_err)
        };
        builder.replay_episode(batch, &seqs, e, &mut act)?;
    }
    Ok(tokens)
}

/// Actions from the model's flat `(rows, 3)` output.
fn to_actions(v: Vec<f32>) -> Vec<Action> {
    v.chunks_exact(3).map(|a| Action { x: a[0], y: a[1], lift: a[2] }).collect()
}

/// The cache after the first `n` sequences' tokens up to and including the
/// trial's image tokens (the demonstrations as the batch holds them).
fn prefix_cache(model: &IcrlModel, b: &Batch, n: usize, dev: &Device) -> Result<KvCache> {
    let prefix = prefix_tensor(model, b, n, dev)?;
    let (_, cache) = model.decode(&prefix, None, false)?;
    Ok(cache.into_iter().map(|(kk, vv)| (kk.detach(), vv.detach())).collect())
}

/// The same prefix's token embeddings on the host, `(n, L, C)` flattened,
/// and its length `L`, for the [`Player`].
fn prefix_tokens(
    model: &IcrlModel,
    b: &Batch,
    n: usize,
    dev: &Device,
) -> Result<(Vec<f32>, usize)> {
    let prefix = prefix_tensor(model, b, n, dev)?;
    let len = prefix.dim(1)?;
    Ok((prefix.flatten_all()?.to_vec1()?, len))
}

/// The first `n` sequences' token embeddings up to and including the
/// trial's image tokens, `(n, L, C)`, without their graph.
fn prefix_tensor(model: &IcrlModel, b: &Batch, n: usize, dev: &Device) -> Result<Tensor> {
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
    Ok(tokens.narrow(1, 0, (k - 1) * (p + h + 1) + p)?.detach())
}
