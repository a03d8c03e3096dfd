//! Exploration learned by policy gradient (`explore.learned`, the attempts
//! context): a Gaussian head whose mean is the model's action and whose
//! deviation, one per attempt, is the parameter [`SCALE_PARAM`] (its log).
//!
//! Before each training step the batch's sequences are made into groups of
//! `explore.group` plays of one task ([`into_groups`]): the same drawing,
//! dynamics and goal image, each play with noise of its own. The model then
//! plays them ([`crate::on_policy::play_attempts`]), the attempts with that
//! noise, the trial without. An attempt's return is the mean reward of the
//! episodes after it, its advantage that return less the mean of the other
//! plays of its group (the leave-one-out baseline), and the REINFORCE loss
//! ([`policy_gradient_loss`]) moves each attempt's log-deviation along
//! `advantage * (|n|^2 - 2)` summed over its steps, `n` the standard draws
//! behind its noise. The mean action keeps the imitation objective: its
//! policy-gradient term carries the same advantages on every coordinate of
//! every step, a variance the 2-core budget cannot average away.

use candle_core::{Device, Tensor, Var};
use candle_nn::Init;
use icrl_env::{Batch, SequenceBuilder, OBS_DIM};
use rand::{Rng, SeedableRng};

use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::model::IcrlModel;
use crate::params::Params;

/// Plays the attempts of `batch` exploring with the learned deviations
/// (`log_scale`): the sequences made into groups with noise of draw `draw`,
/// played by the model, and scored; returns the weighted policy-gradient loss
/// of the deviations and the episodes' image tokens (as
/// [`crate::on_policy::play_attempts`]).
pub fn play_exploring(
    model: &IcrlModel,
    builder: &SequenceBuilder,
    batch: &mut Batch,
    log_scale: &Var,
    cfg: &TrainConfig,
    draw: u64,
) -> Result<(Tensor, Tensor)> {
    let played = scales(log_scale)?;
    let seed = icrl_env::world::seed::EXPLORE_NOISE.at(cfg.seed, draw);
    into_groups(batch, cfg.explore.group, &played, seed)?;
    let tokens = crate::on_policy::play_attempts(model, builder, batch)?;
    let rewards = episode_rewards(batch);
    let adv = advantages(&rewards, batch.batch, batch.episodes, cfg.explore.group);
    let energy = noise_energy(batch);
    let pg = policy_gradient_loss(log_scale.as_tensor(), &played, &adv, &energy, batch.horizon)?;
    Ok(((pg * cfg.explore.weight)?, tokens))
}

/// The parameter holding the attempts' log-deviations, one per attempt.
pub const SCALE_PARAM: &str = "explore.log_scale";

/// The index of the reward among a step token's features.
const REWARD: usize = 5;

/// The learned log-deviations, when `explore.learned` is set: a parameter of
/// `episodes - 1` entries (every episode but the trial) in `params`, created
/// at `ln(explore.init_scale)`. Call it before the optimiser is built, so
/// that it trains, and before a checkpoint is loaded, so that it is restored.
pub fn scale_param(cfg: &TrainConfig, params: &Params, dev: &Device) -> Result<Option<Var>> {
    if !cfg.explore.learned {
        return Ok(None);
    }
    let attempts = cfg.data.sequence.episodes - 1;
    let init = Init::Const(f64::from(cfg.explore.init_scale).ln());
    params.var_builder(dev).get_with_hints(attempts, SCALE_PARAM, init)?;
    let var = params.named().into_iter().find(|(n, _)| n == SCALE_PARAM).map(|(_, v)| v);
    var.map(Some).ok_or_else(|| Error::Config(format!("{SCALE_PARAM} was not created")))
}

/// The deviations `exp(log_scale)`.
pub fn scales(log_scale: &Var) -> Result<Vec<f32>> {
    Ok(log_scale.as_tensor().exp()?.to_vec1()?)
}

/// Makes `batch` into groups of `group` plays of one task: every sequence
/// takes the task, goal images, dynamics, targets and mask of its group's
/// first one, and each of its attempts (every episode but the last) is noised
/// with deviation `scales[e]` by a seed of its own drawn from `seed`; the
/// trial is not noised. The step tokens are the replays' to write.
pub fn into_groups(batch: &mut Batch, group: usize, scales: &[f32], seed: u64) -> Result<()> {
    let (n, k, h, s) = (batch.batch, batch.episodes, batch.horizon, batch.image_size);
    if group == 0 || n % group != 0 || scales.len() + 1 != k || batch.setups.len() != n * k {
        return Err(Error::Config(format!(
            "cannot group a batch of {n} sequences of {k} episodes ({} setups) by {group} with {} scales",
            batch.setups.len(),
            scales.len()
        )));
    }
    let act = icrl_env::ACTION_DIM;
    let dyn_dim = icrl_env::DYNAMICS_DIM;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for b in 0..n {
        let first = b - b % group;
        if b != first {
            let copy = |v: &mut Vec<f32>, per: usize| {
                v.copy_within(first * k * per..(first + 1) * k * per, b * k * per)
            };
            copy(&mut batch.images, s * s);
            copy(&mut batch.dynamics, dyn_dim);
            copy(&mut batch.targets, h * act);
            copy(&mut batch.mask, h);
            for e in 0..k {
                batch.setups[b * k + e] = batch.setups[first * k + e].clone();
            }
        }
        for e in 0..k {
            let setup = &mut batch.setups[b * k + e];
            setup.noise_sd = scales.get(e).copied().unwrap_or(0.0);
            setup.noise_seed = rng.gen();
        }
    }
    Ok(())
}

/// The mean reward of each played episode, `(B, K)` row-major: the rewards
/// the step tokens after its actions carry.
pub fn episode_rewards(batch: &Batch) -> Vec<f32> {
    let (n, k, h) = (batch.batch, batch.episodes, batch.horizon);
    (0..n * k)
        .map(|ep| {
            let tokens = (1..=h).map(|t| batch.steps[(ep * (h + 1) + t) * OBS_DIM + REWARD]);
            tokens.sum::<f32>() / h as f32
        })
        .collect()
}

/// The advantage of each attempt, `(B, K - 1)` row-major, from the episodes'
/// mean rewards `(B, K)`: the mean reward of the episodes after the attempt,
/// less the same figure's mean over the other plays of its group.
pub fn advantages(rewards: &[f32], n: usize, k: usize, group: usize) -> Vec<f32> {
    let later = |b: usize, e: usize| -> f32 {
        rewards[b * k + e + 1..(b + 1) * k].iter().sum::<f32>() / (k - e - 1) as f32
    };
    let mut out = Vec::with_capacity(n * (k - 1));
    for b in 0..n {
        let first = b - b % group;
        for e in 0..k - 1 {
            let others: f32 =
                (first..first + group).filter(|&o| o != b).map(|o| later(o, e)).sum::<f32>();
            out.push(later(b, e) - others / (group - 1) as f32);
        }
    }
    out
}

/// Each attempt's `sum_t |n_t|^2`, `(B, K - 1)` row-major, `n_t` the standard
/// draws behind its noise ([`icrl_env::EpisodeSetup::noise_draws`]).
pub fn noise_energy(batch: &Batch) -> Vec<f32> {
    let (n, k, h) = (batch.batch, batch.episodes, batch.horizon);
    (0..n)
        .flat_map(|b| (0..k - 1).map(move |e| (b, e)))
        .map(|(b, e)| {
            let draws = batch.setups[b * k + e].noise_draws(h);
            draws.iter().map(|[x, y]| x * x + y * y).sum()
        })
        .collect()
}

/// The REINFORCE loss of the deviations: minus the mean over sequences and
/// steps of `advantage * log N(executed; mean, exp(log_scale))`, where an
/// attempt's executed actions lay `played * |n|` from its mean (`played`
/// the deviations it was played with, `energy` its `sum_t |n_t|^2`). Only
/// `log_scale` `(K - 1,)` carries a gradient; at `log_scale = ln played` it
/// is `-sum_b advantage * (energy - 2 H) / (B H)` per attempt.
pub fn policy_gradient_loss(
    log_scale: &Tensor,
    played: &[f32],
    advantages: &[f32],
    energy: &[f32],
    horizon: usize,
) -> Result<Tensor> {
    let attempts = played.len();
    let n = advantages.len() / attempts.max(1);
    if attempts == 0 || advantages.len() != n * attempts || energy.len() != advantages.len() {
        return Err(Error::Config(format!(
            "policy-gradient inputs disagree: {attempts} attempts, {} advantages, {} energies",
            advantages.len(),
            energy.len()
        )));
    }
    let dev = log_scale.device();
    // |executed - mean|^2 per attempt: played^2 * energy.
    let sq: Vec<f32> =
        energy.iter().enumerate().map(|(i, e)| played[i % attempts].powi(2) * e).collect();
    let sq = Tensor::from_vec(sq, (n, attempts), dev)?;
    let adv = Tensor::from_vec(advantages.to_vec(), (n, attempts), dev)?;
    let ls = log_scale.reshape((1, attempts))?;
    let inv_var = (ls.clone() * -2.0)?.exp()?;
    // log N summed over an attempt's H steps in 2 dimensions, less constants.
    let log_p = ((sq.broadcast_mul(&inv_var)? * -0.5)?
        - (ls * (2.0 * horizon as f64))?.broadcast_as((n, attempts))?)?;
    let objective = (adv * log_p)?.sum_all()?;
    Ok((objective * (-1.0 / (n * horizon) as f64))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advantages_are_the_later_return_less_the_others_of_the_group() {
        // Two groups of two, K = 3: rewards per episode.
        let r = [
            -0.3, -0.2, -0.1, // b0
            -0.3, -0.4, -0.3, // b1
            -0.5, -0.1, -0.1, // b2
            -0.5, -0.1, -0.1, // b3
        ];
        let a = advantages(&r, 4, 3, 2);
        let close = |x: f32, y: f32| (x - y).abs() < 1e-6;
        // b0, attempt 0: later mean -0.15 against b1's -0.35.
        assert!(close(a[0], 0.2) && close(a[2], -0.2), "{a:?}");
        // attempt 1: the trial only, -0.1 against -0.3.
        assert!(close(a[1], 0.2) && close(a[3], -0.2), "{a:?}");
        assert!(a[4..].iter().all(|&v| v == 0.0), "equal plays, no advantage: {a:?}");
    }

    #[test]
    fn the_gradient_is_the_closed_form_and_points_to_the_better_scale() {
        let dev = Device::Cpu;
        let played = [0.1f32, 0.2];
        let (adv, energy) = ([0.5f32, -0.25, -0.5, 1.0], [30.0f32, 40.0, 70.0, 70.0]);
        let h = 25;
        let ls = Var::from_vec(played.iter().map(|p| p.ln()).collect(), 2, &dev).unwrap();
        let loss = policy_gradient_loss(ls.as_tensor(), &played, &adv, &energy, h).unwrap();
        let g: Vec<f32> = loss.backward().unwrap().get(ls.as_tensor()).unwrap().to_vec1().unwrap();
        for e in 0..2 {
            let want: f32 =
                (0..2).map(|b| adv[b * 2 + e] * (energy[b * 2 + e] - 2.0 * h as f32)).sum::<f32>()
                    / (2 * h) as f32;
            assert!((g[e] + want).abs() < 1e-5, "attempt {e}: {} against {}", g[e], -want);
        }
        // Attempt 0: the play with less noise than expected (energy 30 < 2H) did
        // better, the one with more did worse: a smaller scale lowers the loss.
        // Attempt 1: the noisier play did better: a larger one does.
        assert!(g[0] > 0.0 && g[1] < 0.0, "{g:?}");
        let bad = policy_gradient_loss(ls.as_tensor(), &played, &adv[..3], &energy, h);
        assert!(bad.is_err());
    }

    #[test]
    fn groups_share_the_task_and_draw_their_own_noise() {
        let env = icrl_env::EnvConfig::default();
        let corpus = std::sync::Arc::new(
            icrl_env::Corpus::synthetic(Default::default(), env.horizon).unwrap(),
        );
        let sampler = icrl_env::TaskSampler::new(
            corpus,
            icrl_env::Split::Train,
            icrl_env::PoolSize::All,
            0,
            env.augment.clone(),
        )
        .unwrap();
        let seq = icrl_env::SequenceConfig {
            episodes: 3,
            context: icrl_env::Context::Attempts,
            ..Default::default()
        };
        let builder = icrl_env::SequenceBuilder::new(sampler, env, seq).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut b = builder.build(4, &mut rng).unwrap();
        assert!(into_groups(&mut b, 3, &[0.1, 0.2], 0).is_err(), "3 does not divide 4");
        assert!(into_groups(&mut b, 2, &[0.1], 0).is_err(), "one scale per attempt");
        into_groups(&mut b, 2, &[0.1, 0.2], 9).unwrap();
        let per = 3 * b.image_size * b.image_size;
        assert_eq!(b.images[..per], b.images[per..2 * per], "a group's plays see one image");
        assert_ne!(b.images[..per], b.images[2 * per..3 * per], "groups differ");
        assert_eq!(b.setups[0].task, b.setups[3].task);
        assert_eq!(b.setups[0].reset_seed, b.setups[3].reset_seed);
        assert_ne!(b.setups[0].noise_seed, b.setups[3].noise_seed, "noise of its own");
        let sds: Vec<f32> = b.setups[..3].iter().map(|u| u.noise_sd).collect();
        assert_eq!(sds, [0.1, 0.2, 0.0], "the trial is not noised");
        let energy = noise_energy(&b);
        assert_eq!(energy.len(), 4 * 2);
        // sum of 2H squared standard normals: mean 2H = 2 * horizon.
        let mean = energy.iter().sum::<f32>() / energy.len() as f32;
        assert!((mean / (2.0 * b.horizon as f32) - 1.0).abs() < 0.3, "{mean}");
    }
}
