//! Learning from one's own rewards (the `attempts` context, DESIGN section 2):
//! no demonstration; the policy plays attempt 1 (zero-shot), then attempt 2
//! with attempt 1 and its rewards in context, and so on. The figure is the
//! distance of each attempt: the in-context learning curve from reward alone.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::evaluation::one_shot::{Interval, SuccessRate};
use crate::evaluation::rollout::{rollout, Actor};
use crate::policies::continuity_oracle::ContinuityOracle;
use crate::policies::image_oracle::ImageOracle;
use crate::policies::policy::Policy;
use crate::policies::reward_oracles::{InkPosterior, Trilateration};
use crate::tasks::task_sampler::{Pairing, TaskSampler};
use crate::world::stroke_env::EnvConfig;
use crate::world::task::Task;

/// One policy's distance per attempt on one task set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttemptCurve {
    /// The policy's name.
    pub policy: String,
    /// The closed-loop distance of attempt 1, 2, ..., with 95% intervals over tasks.
    pub distance: Vec<Interval>,
    /// Each attempt's success rates at [`crate::evaluation::one_shot::SUCCESS_THRESHOLDS`].
    pub success: Vec<Vec<SuccessRate>>,
    /// Each task's distance per attempt (`per_task[i][k]`): paired comparisons
    /// between attempts and policies.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_task: Vec<Vec<f64>>,
}

impl AttemptCurve {
    /// The mean distance of each attempt.
    pub fn means(&self) -> Vec<f64> {
        self.distance.iter().map(|i| i.mean).collect()
    }

    /// The mean over tasks of `attempt k - attempt 1` with its 95% interval
    /// (paired: each task against itself), for `k` = 2, 3, ....
    pub fn gains(&self) -> Vec<Interval> {
        let k = self.distance.len();
        (1..k)
            .map(|j| {
                let d: Vec<f64> = self.per_task.iter().map(|t| t[j] - t[0]).collect();
                Interval::of(&d)
            })
            .collect()
    }
}

/// `count` held-out (or training) tasks for an attempts evaluation, drawn with
/// `seed`: the first task of [`crate::evaluation::one_shot::sample_eval_tasks`]'s `same` sequences,
/// so the tasks are those of the one-shot evaluation with the same seed.
pub fn attempt_tasks(sampler: &TaskSampler, count: usize, seed: u64) -> Result<Vec<Task>> {
    Ok(crate::evaluation::one_shot::sample_eval_tasks(sampler, Pairing::Same, count, seed)?
        .into_iter()
        .map(|mut s| s.swap_remove(0))
        .collect())
}

/// Plays `attempts` closed-loop attempts at each task with `policy`, its
/// context growing across them (reset once per task). Rollout `i` uses seed
/// `seed + i` for its goal images' noise, so policies compared with the same
/// seed see the same images.
pub fn evaluate_attempts(
    policy: &mut dyn Policy,
    tasks: &[Task],
    attempts: usize,
    cfg: &EnvConfig,
    seed: u64,
) -> Result<AttemptCurve> {
    if attempts == 0 {
        return Err(Error::Config("an attempts evaluation needs at least one attempt".into()));
    }
    let actors = vec![Actor::Policy; attempts];
    let mut per_task = Vec::with_capacity(tasks.len());
    for (i, task) in tasks.iter().enumerate() {
        let seq = vec![task.clone(); attempts];
        let s = seed.wrapping_add(i as u64);
        let recs = rollout(&seq, &actors, policy, cfg, s).map_err(|e| e.at_task(i, s))?;
        per_task.push(recs.iter().map(|r| r.distance()).collect::<Vec<f64>>());
    }
    let column = |k: usize| per_task.iter().map(|t: &Vec<f64>| t[k]).collect::<Vec<f64>>();
    Ok(AttemptCurve {
        policy: policy.name(),
        distance: (0..attempts).map(|k| Interval::of(&column(k))).collect(),
        success: (0..attempts).map(|k| SuccessRate::all(&column(k))).collect(),
        per_task,
    })
}

/// The reference policies of an attempts evaluation, beside the model's
/// curve: [`Trilateration`] (rewards only), [`ImageOracle`] (what the model
/// is told: the goal image, its own actions, pens and rewards),
/// [`ContinuityOracle`] (told the same, using that the expert's points follow
/// one another along the strokes), [`InkPosterior`] (privileged: the clean ink through the true dynamics, and
/// the rewards) and `mean` (the context-free mean policy of `train`'s pool,
/// as in [`crate::evaluation::one_shot::reference_policies`]).
pub fn attempt_references(
    train: &TaskSampler,
    cfg: &EnvConfig,
    seed: u64,
) -> Result<Vec<Box<dyn Policy>>> {
    let mean = crate::evaluation::one_shot::reference_policies(train, Pairing::Same, cfg, seed)?
        .into_iter()
        .find(|p| p.name() == "mean")
        .ok_or_else(|| Error::Config("the reference policies lack the mean policy".into()))?;
    Ok(vec![
        Box::new(Trilateration::default()),
        Box::new(ImageOracle::default()),
        Box::new(ContinuityOracle::default()),
        Box::new(InkPosterior::default()),
        mean,
    ])
}

/// One policy's first attempt, then another's: `first` plays episode 1 of
/// each sequence while `then` reads it token by token (as it would read a
/// demonstration: the executed actions, pens and rewards), and `then` plays
/// every later episode. With a reward-learning floor as `then`, its curve
/// says what the model's own first attempt can teach.
pub struct Handover<A, B> {
    /// Plays attempt 1.
    pub first: A,
    /// Reads attempt 1, then plays the rest.
    pub then: B,
    episode: usize,
}

impl<A: Policy, B: Policy> Handover<A, B> {
    /// `first`'s attempt 1, then `then`.
    pub fn new(first: A, then: B) -> Self {
        Handover { first, then, episode: 0 }
    }
}

impl<A: Policy, B: Policy> Policy for Handover<A, B> {
    fn name(&self) -> String {
        format!("{} then {}", self.first.name(), self.then.name())
    }
    fn reset(&mut self) -> Result<()> {
        self.episode = 0;
        self.first.reset()?;
        self.then.reset()
    }
    fn begin_episode(&mut self, goal: &crate::world::render::GoalImage) -> Result<()> {
        self.episode += 1;
        if self.episode == 1 {
            self.first.begin_episode(goal)?;
        }
        self.then.begin_episode(goal)
    }
    fn act(
        &mut self,
        obs: &crate::world::stroke_env::Observation,
    ) -> Result<crate::world::task::Action> {
        // `then` answers every step token so that its context grows as in a
        // demonstration; in attempt 1 the executed action is `first`'s.
        let own = self.then.act(obs)?;
        if self.episode == 1 {
            self.first.act(obs)
        } else {
            Ok(own)
        }
    }
    fn end_episode(&mut self, last: &crate::world::stroke_env::Observation) -> Result<()> {
        if self.episode == 1 {
            self.first.end_episode(last)?;
        }
        self.then.end_episode(last)
    }
    fn observe_task(&mut self, task: &Task) {
        self.first.observe_task(task);
        self.then.observe_task(task)
    }
}

/// Exploration at evaluation: plays `inner` with Gaussian noise added to the
/// (x, y) of every action of the first episodes after each reset, of
/// deviation `sds[e]` in episode `e`, the later episodes as `inner` chose
/// them. The environment executes the noisy actions, so their pen positions
/// and rewards, which the next tokens carry, are those of what was executed
/// (as in a training sequence with `attempt_noise`). The noise is seeded
/// once, at construction.
pub struct Explore<P> {
    /// The policy that chooses the actions.
    pub inner: P,
    /// The noise's deviation in each noisy episode after a reset.
    pub sds: Vec<f32>,
    /// Whether the deviations are the model's own (learned), for the name.
    learned: bool,
    rng: rand_chacha::ChaCha8Rng,
    episode: usize,
}

impl<P: Policy> Explore<P> {
    /// `inner` exploring with deviation `sd` in its first `noisy` episodes.
    pub fn new(inner: P, sd: f32, noisy: usize, seed: u64) -> Result<Self> {
        Self::with_deviations(inner, vec![sd; noisy], false, seed)
    }

    /// `inner` exploring with deviation `sds[e]` in episode `e` after each
    /// reset; `learned` says that they are the model's own (a model trained
    /// with a learned exploration), which its name then says.
    pub fn with_deviations(inner: P, sds: Vec<f32>, learned: bool, seed: u64) -> Result<Self> {
        if let Some(bad) = sds.iter().find(|sd| !(sd.is_finite() && **sd >= 0.0)) {
            return Err(Error::Config(format!(
                "exploration noise must be finite and >= 0, got {bad}"
            )));
        }
        let rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(
            crate::world::seed::ROLLOUT_NOISE.of(seed),
        );
        Ok(Explore { inner, sds, learned, rng, episode: 0 })
    }
}

impl<P: Policy> Policy for Explore<P> {
    fn name(&self) -> String {
        match (self.learned, self.sds.first()) {
            (true, _) => format!("{} (explore learned)", self.inner.name()),
            (false, Some(sd)) if self.sds.iter().all(|s| s == sd) => {
                format!("{} (explore {sd})", self.inner.name())
            }
            (false, _) => format!("{} (explore {:?})", self.inner.name(), self.sds),
        }
    }
    fn reset(&mut self) -> Result<()> {
        self.episode = 0;
        self.inner.reset()
    }
    fn begin_episode(&mut self, goal: &crate::world::render::GoalImage) -> Result<()> {
        self.episode += 1;
        self.inner.begin_episode(goal)
    }
    fn act(
        &mut self,
        obs: &crate::world::stroke_env::Observation,
    ) -> Result<crate::world::task::Action> {
        use rand_distr::{Distribution, StandardNormal};
        let mut a = self.inner.act(obs)?;
        let sd = self.episode.checked_sub(1).and_then(|e| self.sds.get(e)).copied().unwrap_or(0.0);
        if sd > 0.0 {
            let (nx, ny): (f32, f32) =
                (StandardNormal.sample(&mut self.rng), StandardNormal.sample(&mut self.rng));
            a.x += sd * nx;
            a.y += sd * ny;
        }
        Ok(a)
    }
    fn end_episode(&mut self, last: &crate::world::stroke_env::Observation) -> Result<()> {
        self.inner.end_episode(last)
    }
    fn observe_task(&mut self, task: &Task) {
        self.inner.observe_task(task)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::corpus::{Corpus, Split};
    use crate::tasks::task_sampler::PoolSize;

    #[test]
    fn the_curve_holds_one_figure_per_attempt_and_the_references_fall() {
        let corpus = std::sync::Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let cfg = EnvConfig::default();
        let test =
            TaskSampler::new(corpus.clone(), Split::Test, PoolSize::All, 2, cfg.augment.clone())
                .unwrap();
        let train =
            TaskSampler::new(corpus, Split::Train, PoolSize::Finite(64), 0, cfg.augment.clone())
                .unwrap();
        let tasks = attempt_tasks(&test, 12, 2).unwrap();
        assert_eq!(tasks.len(), 12);
        let same =
            crate::evaluation::one_shot::sample_eval_tasks(&test, Pairing::Same, 12, 2).unwrap();
        assert_eq!(tasks[3], same[3][0], "the one-shot evaluation's tasks");
        let refs = attempt_references(&train, &cfg, 0).unwrap();
        let names: Vec<String> = refs.iter().map(|r| r.name()).collect();
        assert_eq!(
            names,
            ["reward-trilateration", "reward-image", "reward-continuity", "reward-ink", "mean"]
        );
        let curves: Vec<AttemptCurve> = refs
            .into_iter()
            .map(|mut p| evaluate_attempts(p.as_mut(), &tasks, 4, &cfg, 7).unwrap())
            .collect();
        for c in &curves {
            assert_eq!((c.distance.len(), c.success.len(), c.per_task.len()), (4, 4, 12));
            assert_eq!(c.gains().len(), 3);
        }
        let [tri, image, continuity, ink, mean] = [0, 1, 2, 3, 4].map(|k| curves[k].means());
        assert!(tri[3] < 1e-4 && ink[3] < 0.02, "{tri:?} {ink:?}");
        assert!(ink[1] < ink[0] && ink[2] < ink[1], "the ink posterior falls: {ink:?}");
        // Told only the image and its own steps, it falls at every attempt and
        // its own probes fix the point by attempt 4; it cannot beat the oracle
        // that is given the clean ink and the dynamics before attempt 4.
        assert!(image.windows(2).all(|w| w[1] < w[0]), "{image:?}");
        assert!(image[3] < 1e-3, "{image:?}");
        assert!(image[1] >= ink[1] - 0.01, "{image:?} {ink:?}");
        // The path's continuity: the same first attempt, then two circles a
        // step already fix it far better than the image's posterior does.
        assert_eq!(continuity[0], image[0], "attempt 1 is reward-image's");
        assert!(continuity[2] < 0.5 * image[2] && continuity[3] < 1e-3, "{continuity:?}");
        // The mean policy ignores its context: the same figure at every attempt.
        assert!(mean.iter().all(|&m| (m - mean[0]).abs() < 1e-12), "{mean:?}");
        eprintln!("reward-image {image:?}, reward-ink {ink:?}, trilateration {tri:?}");
        assert!(curves[0].gains()[2].mean < -0.1, "paired gain of attempt 4 over 1");
        let mut p = Trilateration::default();
        assert!(evaluate_attempts(&mut p, &tasks, 0, &cfg, 7).is_err());
        // Same seed, same curve.
        assert_eq!(evaluate_attempts(&mut p, &tasks, 2, &cfg, 7).unwrap().per_task[0].len(), 2);
        // Exploring, the mean policy's noisy attempts are worse and its last is its own.
        let mut mean_policy =
            crate::evaluation::one_shot::reference_policies(&train, Pairing::Same, &cfg, 0)
                .unwrap()
                .into_iter()
                .find(|p| p.name() == "mean")
                .unwrap();
        let mut explore = Explore::new(mean_policy.as_mut(), 0.1, 2, 3).unwrap();
        assert_eq!(explore.name(), "mean (explore 0.1)");
        let e = evaluate_attempts(&mut explore, &tasks, 3, &cfg, 7).unwrap().means();
        assert!(e[0] > mean[0] && e[1] > mean[1], "{e:?} vs {mean:?}");
        assert!((e[2] - mean[2]).abs() < 1e-12, "the last attempt is not noised: {e:?}");
        assert!(Explore::new(Trilateration::default(), f32::NAN, 1, 0).is_err());
        // Per-episode deviations: the same stream as one deviation where they agree,
        // and a zero deviation leaves its episode as the policy chose it.
        let mut same =
            Explore::with_deviations(mean_policy.as_mut(), vec![0.1, 0.1], false, 3).unwrap();
        assert_eq!(same.name(), "mean (explore 0.1)");
        assert_eq!(evaluate_attempts(&mut same, &tasks, 3, &cfg, 7).unwrap().means(), e);
        let mut first =
            Explore::with_deviations(mean_policy.as_mut(), vec![0.1, 0.0], true, 3).unwrap();
        assert_eq!(first.name(), "mean (explore learned)");
        let f = evaluate_attempts(&mut first, &tasks, 3, &cfg, 7).unwrap();
        let mut one = Explore::new(mean_policy.as_mut(), 0.1, 1, 3).unwrap();
        let o = evaluate_attempts(&mut one, &tasks, 3, &cfg, 7).unwrap();
        assert_eq!(f.per_task, o.per_task, "deviation 0 draws nothing: {:?}", f.means());
        assert!((f.means()[1] - mean[1]).abs() < 1e-12 && f.means()[0] > mean[0]);
        assert!(Explore::with_deviations(mean_policy.as_mut(), vec![0.1, -1.0], true, 0).is_err());
        // Handed over after the mean policy's attempt 1, the continuity floor
        // plays attempt 1 as the mean does and learns from its rewards.
        let mut relay = Handover::new(mean_policy.as_mut(), ContinuityOracle::default());
        assert_eq!(relay.name(), "mean then reward-continuity");
        let h = evaluate_attempts(&mut relay, &tasks, 3, &cfg, 7).unwrap().means();
        assert!((h[0] - mean[0]).abs() < 1e-12, "{h:?} vs {mean:?}");
        assert!(h[1] < 0.75 * h[0] && h[2] < 0.01, "{h:?}");
    }
}
