//! An environment over a task distribution, with Gymnasium's reset semantics:
//! every `reset` starts an episode of a task drawn from a split (or of the
//! current task again, or of a task paired with it), all randomness drawn from
//! one RNG that `reset(Some(seed))` reseeds. The Python package's
//! `icrl/Strokes-v0` and `icrl-env episodes` both run on it, so the same seed
//! gives the same episodes in either.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::tasks::task_sampler::{Pairing, TaskSampler};
use crate::world::stroke_env::{EnvConfig, EpisodeStart, Info, Step, StrokeEnv};
use crate::world::task::{Action, Task};

/// Which task the next episode has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NextTask {
    /// A task drawn from the sampler (a fresh one when N = all). The default.
    #[default]
    Fresh,
    /// The current task again (new image noise): the in-context trial after a
    /// demonstration.
    Same,
    /// The same dynamics with another drawing of the same character (`cross`)
    /// or of another character (`transfer`).
    Paired(Pairing),
}

impl std::str::FromStr for NextTask {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "fresh" => Ok(NextTask::Fresh),
            "same" => Ok(NextTask::Same),
            "cross" => Ok(NextTask::Paired(Pairing::Cross)),
            "transfer" => Ok(NextTask::Paired(Pairing::Transfer)),
            _ => Err(Error::Config(format!(
                "the next task must be fresh, same, cross or transfer, got {s:?}"
            ))),
        }
    }
}

/// A [`StrokeEnv`] whose task changes at each reset.
#[derive(Debug, Clone)]
pub struct TaskEnv {
    sampler: TaskSampler,
    cfg: EnvConfig,
    rng: ChaCha8Rng,
    env: Option<StrokeEnv>,
}

impl TaskEnv {
    /// Over `sampler`'s tasks. Until the first seeded reset, the RNG is seeded
    /// from the operating system, as Gymnasium's environments are (feature
    /// `entropy`; without it, with 0).
    pub fn new(sampler: TaskSampler, cfg: EnvConfig) -> Result<TaskEnv> {
        cfg.validate()?;
        if sampler.corpus().horizon() != cfg.horizon {
            return Err(Error::ShapeMismatch {
                what: "corpus horizon".into(),
                expected: cfg.horizon,
                got: sampler.corpus().horizon(),
            });
        }
        #[cfg(feature = "entropy")]
        let rng = ChaCha8Rng::from_entropy();
        #[cfg(not(feature = "entropy"))]
        let rng = ChaCha8Rng::seed_from_u64(0);
        Ok(TaskEnv { sampler, cfg, rng, env: None })
    }

    /// Starts an episode. `seed` reseeds the RNG first; `next` picks the task
    /// (`Same` and `Paired` need a previous episode).
    pub fn reset(&mut self, seed: Option<u64>, next: NextTask) -> Result<(EpisodeStart, Info)> {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        let task = match (next, self.env.as_ref()) {
            (NextTask::Fresh, _) => self.sampler.sample(&mut self.rng)?,
            (NextTask::Same, Some(env)) => env.task().clone(),
            (NextTask::Paired(p), Some(env)) => {
                self.sampler.episode_tasks(env.task(), p, 2, &mut self.rng)?.remove(1)
            }
            (_, None) => {
                return Err(Error::Config(format!(
                "the next task {next:?} needs a previous episode: reset with the fresh task first"
            )))
            }
        };
        let noise_seed = self.rng.gen::<u64>();
        let mut env = StrokeEnv::new(task, self.cfg.clone())?;
        let start = env.reset(noise_seed);
        self.env = Some(env);
        Ok(start)
    }

    /// One step of the current episode.
    pub fn step(&mut self, action: &Action) -> Result<Step> {
        self.env.as_mut().ok_or(Error::EpisodeOver)?.step(action)
    }

    /// The current episode's environment (None before the first reset).
    pub fn current(&self) -> Option<&StrokeEnv> {
        self.env.as_ref()
    }

    /// The current task.
    pub fn task(&self) -> Option<&Task> {
        self.env.as_ref().map(StrokeEnv::task)
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The task sampler.
    pub fn sampler(&self) -> &TaskSampler {
        &self.sampler
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::corpus::{Corpus, Split};
    use crate::tasks::task_sampler::PoolSize;
    use std::sync::Arc;

    fn task_env() -> TaskEnv {
        let corpus = Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let sampler =
            TaskSampler::new(corpus, Split::Test, PoolSize::All, 0, Default::default()).unwrap();
        TaskEnv::new(sampler, EnvConfig::default()).unwrap()
    }

    fn episode(e: &mut TaskEnv, seed: Option<u64>, next: NextTask) -> (Vec<f32>, Vec<f32>) {
        let (start, _) = e.reset(seed, next).unwrap();
        let expert = e.current().unwrap().expert_actions().to_vec();
        let rewards = expert.iter().map(|a| e.step(a).unwrap().reward).collect();
        (start.goal.pixels, rewards)
    }

    #[test]
    fn a_seed_fixes_every_later_episode_and_same_repeats_the_task() {
        let mut a = task_env();
        let mut b = task_env();
        let ea: Vec<_> = [Some(7), None, None]
            .into_iter()
            .map(|s| episode(&mut a, s, NextTask::Fresh))
            .collect();
        let eb: Vec<_> = [Some(7), None, None]
            .into_iter()
            .map(|s| episode(&mut b, s, NextTask::Fresh))
            .collect();
        assert_eq!(ea, eb);
        assert_ne!(ea[0].0, ea[1].0, "a fresh task each reset");
        let task = a.task().unwrap().clone();
        a.reset(None, NextTask::Same).unwrap();
        assert_eq!(a.task().unwrap(), &task);
        a.reset(None, NextTask::Paired(Pairing::Transfer)).unwrap();
        assert_eq!(a.task().unwrap().dynamics, task.dynamics);
        assert_ne!(a.task().unwrap().target, task.target);
    }

    #[test]
    fn paired_tasks_need_a_previous_episode_and_steps_need_a_reset() {
        let mut e = task_env();
        assert!(matches!(e.step(&Action { x: 0.5, y: 0.5, lift: 0.0 }), Err(Error::EpisodeOver)));
        let err = e.reset(Some(1), NextTask::Same).unwrap_err();
        assert!(err.to_string().contains("previous episode"), "{err}");
        assert_eq!("transfer".parse::<NextTask>().unwrap(), NextTask::Paired(Pairing::Transfer));
        assert!("sideways".parse::<NextTask>().is_err());
    }
}
