//! Closed-loop episodes: a policy reads the token stream and, when it is the
//! actor, its actions are executed and fed back through the dynamics and rewards.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::policies::policy::Policy;
use crate::world::geometry::Point;
use crate::world::render::GoalImage;
use crate::world::stroke_env::{EnvConfig, StrokeEnv};
use crate::world::task::{Action, Task};

/// Who acts in an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actor {
    /// The policy's own actions are executed (closed loop).
    Policy,
    /// The expert demonstrates: `a*_t` plus stroke noise on (x, y); the policy
    /// only reads the tokens.
    Demonstrator,
}

/// What happened in one episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeRecord {
    /// The goal image shown (with noise).
    #[serde(skip)]
    pub goal: GoalImage,
    /// The executed actions `a_1..a_H`.
    pub actions: Vec<Action>,
    /// The pen positions `p_1..p_H`.
    pub pens: Vec<Point>,
    /// The rewards `r_1..r_H`.
    pub rewards: Vec<f32>,
    /// The ink written (canvas segments).
    #[serde(skip)]
    pub ink: Vec<(Point, Point)>,
}

impl EpisodeRecord {
    /// The mean per-step distance `d = -mean reward`.
    pub fn distance(&self) -> f64 {
        -self.rewards.iter().map(|&r| r as f64).sum::<f64>() / self.rewards.len().max(1) as f64
    }
}

/// The seed of episode `e` of the rollout with seed `seed`.
pub fn episode_seed(seed: u64, e: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((e as u64).wrapping_mul(0xD1B5_4A32_D192_ED03).wrapping_add(1))
}

/// Runs one episode of `env` (already holding its task) with `policy` reading.
pub fn run_episode(
    env: &mut StrokeEnv,
    policy: &mut dyn Policy,
    actor: Actor,
    seed: u64,
) -> Result<EpisodeRecord> {
    let h = env.config().horizon;
    let (start, _) = env.reset(seed);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(crate::world::seed::ROLLOUT_NOISE.of(seed));
    let sigma = env.config().augment.stroke_noise;
    let noise = Normal::new(0.0f32, sigma.max(0.0))
        .map_err(|e| Error::Config(format!("stroke noise: {e}")))?;
    policy.observe_task(env.task());
    let mut rec = EpisodeRecord {
        goal: start.goal,
        actions: Vec::with_capacity(h),
        pens: Vec::with_capacity(h),
        rewards: Vec::with_capacity(h),
        ink: Vec::new(),
    };
    let mut obs = start.obs;
    if actor == Actor::Demonstrator {
        // The demonstration does not depend on the policy: run it, then let the
        // policy read the whole episode at once.
        let mut seen = Vec::with_capacity(h);
        for t in 0..h {
            let e = env.expert_actions()[t];
            let action = if sigma > 0.0 {
                Action {
                    x: e.x + noise.sample(&mut noise_rng),
                    y: e.y + noise.sample(&mut noise_rng),
                    lift: e.lift,
                }
            } else {
                e
            };
            seen.push(obs);
            let step = env.step(&action)?;
            rec.actions.push(action);
            rec.pens.push(step.info.pen);
            rec.rewards.push(step.reward);
            obs = step.obs;
        }
        policy.observe_episode(&rec.goal, &seen, &obs)?;
        rec.ink = env.ink().to_vec();
        return Ok(rec);
    }
    policy.begin_episode(&rec.goal)?;
    for t in 0..h {
        let action = policy.act(&obs)?;
        let step = env.step(&action).map_err(|e| match e {
            Error::InvalidAction { action } => Error::Policy(format!(
                "{} emitted a non-finite action {action:?} at step {}",
                policy.name(),
                t + 1
            )),
            other => other,
        })?;
        rec.actions.push(action);
        rec.pens.push(step.info.pen);
        rec.rewards.push(step.reward);
        obs = step.obs;
    }
    policy.end_episode(&obs)?;
    rec.ink = env.ink().to_vec();
    Ok(rec)
}

/// Runs a sequence: episode `e` on `tasks[e]` with `actors[e]` acting, the policy's
/// context growing across episodes (it is reset once, at the start).
pub fn rollout(
    tasks: &[Task],
    actors: &[Actor],
    policy: &mut dyn Policy,
    cfg: &EnvConfig,
    seed: u64,
) -> Result<Vec<EpisodeRecord>> {
    if tasks.len() != actors.len() {
        return Err(Error::ShapeMismatch {
            what: "actors per task".into(),
            expected: tasks.len(),
            got: actors.len(),
        });
    }
    policy.reset()?;
    tasks
        .iter()
        .zip(actors)
        .enumerate()
        .map(|(e, (task, &actor))| {
            let mut env = StrokeEnv::new(task.clone(), cfg.clone())?;
            run_episode(&mut env, policy, actor, episode_seed(seed, e)).map_err(|err| match err {
                Error::Policy(msg) => Error::Policy(format!("episode {}: {msg}", e + 1)),
                other => other,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::corpus::{Corpus, Split};
    use crate::policies::policy::{CopyPolicy, ExpertPolicy};
    use crate::tasks::task_sampler::{PoolSize, TaskSampler};
    use std::sync::Arc;

    fn tasks() -> Vec<Task> {
        let corpus = Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let s = TaskSampler::new(corpus, Split::Test, PoolSize::Finite(1), 9, Default::default())
            .unwrap();
        vec![s.pool().unwrap()[0].clone(); 2]
    }

    #[test]
    fn copy_after_a_demonstration_scores_the_stroke_noise() {
        let cfg = EnvConfig::default();
        let recs = rollout(
            &tasks(),
            &[Actor::Demonstrator, Actor::Policy],
            &mut CopyPolicy::default(),
            &cfg,
            1,
        )
        .unwrap();
        let d_demo = recs[0].distance();
        let d_copy = recs[1].distance();
        // E||N(0, s^2 I_2)|| = s sqrt(pi / 2) ~ 0.0063 for s = 0.005.
        assert!(d_demo > 0.003 && d_demo < 0.01, "{d_demo}");
        assert!(
            (d_copy - d_demo).abs() < 1e-6,
            "copy replays the demo exactly: {d_copy} vs {d_demo}"
        );
    }

    #[test]
    fn the_expert_acting_scores_zero_and_rollouts_are_deterministic() {
        let cfg = EnvConfig::default();
        let run = || {
            rollout(
                &tasks(),
                &[Actor::Policy, Actor::Policy],
                &mut ExpertPolicy::default(),
                &cfg,
                4,
            )
            .unwrap()
        };
        let a = run();
        assert!(a.iter().all(|r| r.distance() < 1e-6));
        assert_eq!(a, run());
    }
}
