//! Evaluation (DESIGN section 3): mean per-step distance in episode 1 (zero-shot)
//! and episode 2 (one-shot after an expert demonstration), closed loop, with 95%
//! intervals over tasks; and the reference policies' table.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::evaluation::rollout::{rollout, run_episode, Actor};
use crate::policies::finite_posterior::FpsPolicy;
use crate::policies::policy::{CopyPolicy, ExpertPolicy, MeanPolicy, Policy};
use crate::tasks::task_sampler::{Pairing, TaskSampler};
use crate::world::stroke_env::{EnvConfig, StrokeEnv};
use crate::world::task::Task;

/// A mean with its 95% normal interval over `n` values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// The mean.
    pub mean: f64,
    /// Half the width of the 95% interval, `1.96 sd / sqrt(n)`.
    pub half_width: f64,
    /// Number of values.
    pub n: usize,
}

impl Interval {
    /// The mean and 95% interval of `values`.
    pub fn of(values: &[f64]) -> Interval {
        let n = values.len();
        if n == 0 {
            return Interval { mean: f64::NAN, half_width: f64::NAN, n };
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let var = if n > 1 {
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            0.0
        };
        Interval { mean, half_width: 1.96 * (var / n as f64).sqrt(), n }
    }
}

impl std::fmt::Display for Interval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.4} ± {:.4}", self.mean, self.half_width)
    }
}

/// The thresholds of [`SuccessRate`]: an episode succeeds when its mean
/// per-step distance is below the threshold (0.05 is about one pen width at
/// S = 32, 0.1 a legible but wobbly character).
pub const SUCCESS_THRESHOLDS: [f64; 2] = [0.05, 0.1];

/// The share of episodes whose mean per-step distance is below `threshold`,
/// with its 95% Wilson score interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SuccessRate {
    /// The distance threshold.
    pub threshold: f64,
    /// The share of episodes below it.
    pub rate: f64,
    /// The Wilson interval's lower end.
    pub low: f64,
    /// The Wilson interval's upper end.
    pub high: f64,
    /// Number of episodes.
    pub n: usize,
}

impl SuccessRate {
    /// The rate of `distances` below `threshold`.
    pub fn of(distances: &[f64], threshold: f64) -> SuccessRate {
        let n = distances.len();
        let k = distances.iter().filter(|&&d| d < threshold).count();
        let (low, high) = wilson(k, n);
        SuccessRate {
            threshold,
            rate: if n == 0 { f64::NAN } else { k as f64 / n as f64 },
            low,
            high,
            n,
        }
    }

    /// [`SuccessRate::of`] at every threshold of [`SUCCESS_THRESHOLDS`].
    pub fn all(distances: &[f64]) -> Vec<SuccessRate> {
        SUCCESS_THRESHOLDS.iter().map(|&t| SuccessRate::of(distances, t)).collect()
    }
}

impl std::fmt::Display for SuccessRate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.0}% [{:.0}, {:.0}]", 100.0 * self.rate, 100.0 * self.low, 100.0 * self.high)
    }
}

/// The 95% Wilson score interval of `k` successes in `n` trials.
fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let (z, n, p) = (1.96f64, n as f64, k as f64 / n as f64);
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// One policy's figures on one task set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalResult {
    /// The policy's name.
    pub policy: String,
    /// Episode-1 distance with no demonstration (`None` for copy).
    pub zero_shot: Option<Interval>,
    /// The trial's distance after the expert demonstration(s), closed loop:
    /// episode 2 after one (n-shot sequences: the last after K).
    pub one_shot: Option<Interval>,
    /// The one-shot distance at each step `t = 1..H`, averaged over tasks.
    pub one_shot_by_step: Vec<f64>,
    /// Episode 1's success rates at [`SUCCESS_THRESHOLDS`] (empty for copy).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub zero_shot_success: Vec<SuccessRate>,
    /// Episode 2's success rates at [`SUCCESS_THRESHOLDS`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub one_shot_success: Vec<SuccessRate>,
    /// Episode 2's total return (the sum of its rewards, `-H` times its distance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub one_shot_return: Option<Interval>,
}

/// `count` evaluation sequences (episode tasks) drawn from a sampler with `seed`.
pub fn sample_eval_tasks(
    sampler: &TaskSampler,
    pairing: Pairing,
    count: usize,
    seed: u64,
) -> Result<Vec<Vec<Task>>> {
    sample_eval_sequences(sampler, pairing, 2, count, seed)
}

/// `count` evaluation sequences of `episodes` episode tasks each (K =
/// episodes - 1 demonstrations, then the trial): n-shot prompting. With 2 episodes
/// these are exactly [`sample_eval_tasks`]'s.
pub fn sample_eval_sequences(
    sampler: &TaskSampler,
    pairing: Pairing,
    episodes: usize,
    count: usize,
    seed: u64,
) -> Result<Vec<Vec<Task>>> {
    if episodes < 2 {
        return Err(crate::error::Error::Config(format!("an evaluation sequence needs a demonstration and a trial: 2 episodes or more, got {episodes}")));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let t = sampler.sample(&mut rng)?;
            sampler.episode_tasks(&t, pairing, episodes, &mut rng)
        })
        .collect()
}

/// Evaluates a policy on task sequences of at least 2 episode tasks: zero-shot
/// on the first task alone, and "one-shot" on the last after expert
/// demonstrations of all the others (one, for the usual two-episode
/// sequences; K for n-shot sequences of K + 1). Rollout `i` uses seed
/// `seed + i` for its noise, so policies compared with the same seed see the
/// same goal images and demonstrations.
pub fn evaluate(
    policy: &mut dyn Policy,
    tasks: &[Vec<Task>],
    cfg: &EnvConfig,
    seed: u64,
) -> Result<EvalResult> {
    let mut zero = Vec::new();
    let mut one = Vec::new();
    let mut returns = Vec::new();
    let mut by_step = vec![0.0f64; cfg.horizon];
    for (i, seq) in tasks.iter().enumerate() {
        let s = seed.wrapping_add(i as u64);
        if !policy.needs_demonstration() {
            let r = rollout(&seq[..1], &[Actor::Policy], policy, cfg, s)
                .map_err(|e| e.at_task(i, s))?;
            zero.push(r[0].distance());
        }
        if seq.len() < 2 {
            return Err(crate::error::Error::ShapeMismatch {
                what: "episode tasks per evaluation sequence (at least)".into(),
                expected: 2,
                got: seq.len(),
            });
        }
        let mut actors = vec![Actor::Demonstrator; seq.len() - 1];
        actors.push(Actor::Policy);
        let r = rollout(seq, &actors, policy, cfg, s).map_err(|e| e.at_task(i, s))?;
        let trial = &r[seq.len() - 1];
        one.push(trial.distance());
        returns.push(trial.rewards.iter().map(|&v| v as f64).sum::<f64>());
        for (acc, rew) in by_step.iter_mut().zip(&trial.rewards) {
            *acc -= *rew as f64;
        }
    }
    let n = tasks.len().max(1) as f64;
    by_step.iter_mut().for_each(|v| *v /= n);
    Ok(EvalResult {
        policy: policy.name(),
        zero_shot: (!zero.is_empty()).then(|| Interval::of(&zero)),
        one_shot: (!one.is_empty()).then(|| Interval::of(&one)),
        one_shot_by_step: by_step,
        zero_shot_success: if zero.is_empty() { Vec::new() } else { SuccessRate::all(&zero) },
        one_shot_success: if one.is_empty() { Vec::new() } else { SuccessRate::all(&one) },
        one_shot_return: (!returns.is_empty()).then(|| Interval::of(&returns)),
    })
}

/// The seed of demonstration `j` in [`evaluate_demos`]: demonstration 0 uses
/// episode seed 0 and the trial always episode seed 1, as in [`evaluate`]'s
/// one-shot rollout, so one demonstration reproduces the one-shot figure and
/// every number of demonstrations is scored on the same trial episode.
fn demo_seed(seed: u64, j: usize) -> u64 {
    crate::evaluation::rollout::episode_seed(seed, if j == 0 { 0 } else { j + 1 })
}

/// The closed-loop distance of the trial (episode 2's task) after `demos`
/// expert demonstrations of episode 1's task, each with its own noise:
/// `demos = 1` is [`evaluate`]'s one-shot figure, `demos = 0` the trial with
/// no context. Rollout `i` uses seed `seed + i`, as in [`evaluate`].
pub fn evaluate_demos(
    policy: &mut dyn Policy,
    tasks: &[Vec<Task>],
    demos: usize,
    cfg: &EnvConfig,
    seed: u64,
) -> Result<Interval> {
    let mut trial = Vec::with_capacity(tasks.len());
    for (i, seq) in tasks.iter().enumerate() {
        let s = seed.wrapping_add(i as u64);
        let (demo_task, trial_task) = match seq.as_slice() {
            [a, b, ..] => (a, b),
            _ => {
                return Err(crate::error::Error::ShapeMismatch {
                    what: "episode tasks per evaluation sequence".into(),
                    expected: 2,
                    got: seq.len(),
                })
            }
        };
        policy.reset()?;
        let mut env = StrokeEnv::new(demo_task.clone(), cfg.clone())?;
        for j in 0..demos {
            run_episode(&mut env, policy, Actor::Demonstrator, demo_seed(s, j))?;
        }
        let mut env = StrokeEnv::new(trial_task.clone(), cfg.clone())?;
        trial.push(
            run_episode(
                &mut env,
                policy,
                Actor::Policy,
                crate::evaluation::rollout::episode_seed(s, 1),
            )?
            .distance(),
        );
    }
    Ok(Interval::of(&trial))
}

/// How many fresh training tasks the mean policy averages when N = all.
pub const MEAN_POLICY_SAMPLE: usize = 2048;

/// The reference policies for a training sampler: expert, copy, mean (over the
/// pool, or over [`MEAN_POLICY_SAMPLE`] fresh training tasks when N = all) and,
/// when the pool is finite, F-PS (not under the `transfer` pairing: its
/// posterior would range over every query character of the split, which this
/// F-PS does not enumerate).
pub fn reference_policies(
    train: &TaskSampler,
    pairing: Pairing,
    cfg: &EnvConfig,
    seed: u64,
) -> Result<Vec<Box<dyn Policy>>> {
    let mean = match train.pool() {
        Some(pool) => MeanPolicy::from_tasks(pool),
        None => {
            let mut rng = ChaCha8Rng::seed_from_u64(crate::world::seed::MEAN_POLICY_TASKS.of(seed));
            let sample = (0..MEAN_POLICY_SAMPLE)
                .map(|_| train.fresh_task(&mut rng))
                .collect::<Result<Vec<_>>>()?;
            MeanPolicy::from_tasks(&sample)
        }
    };
    let mut out: Vec<Box<dyn Policy>> =
        vec![Box::new(ExpertPolicy::default()), Box::new(CopyPolicy::default()), Box::new(mean)];
    if let (Some(pool), false) = (train.pool(), pairing == Pairing::Transfer) {
        out.push(Box::new(FpsPolicy::new(pool, pairing, train.corpus(), cfg)?));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The held-out synthetic glyphs (N = all, pool seed 4) and the standard environment.
    fn held_out_glyphs() -> (TaskSampler, EnvConfig) {
        let corpus = std::sync::Arc::new(
            crate::data::corpus::Corpus::synthetic(Default::default(), 50).unwrap(),
        );
        let cfg = EnvConfig::default();
        let s = TaskSampler::new(
            corpus,
            crate::data::corpus::Split::Test,
            crate::tasks::task_sampler::PoolSize::All,
            4,
            cfg.augment.clone(),
        )
        .unwrap();
        (s, cfg)
    }

    #[test]
    fn one_demonstration_reproduces_the_one_shot_figure() {
        let (s, cfg) = held_out_glyphs();
        let tasks = sample_eval_tasks(&s, Pairing::Same, 5, 4).unwrap();
        let mut copy = CopyPolicy::default();
        let one = evaluate(&mut copy, &tasks, &cfg, 4).unwrap().one_shot.unwrap();
        assert_eq!(evaluate_demos(&mut copy, &tasks, 1, &cfg, 4).unwrap(), one);
        // Copy replays the first demonstration only: more demonstrations change nothing.
        assert_eq!(evaluate_demos(&mut copy, &tasks, 3, &cfg, 4).unwrap(), one);
        let mut mean = MeanPolicy::from_tasks(tasks.iter().map(|t| &t[0]));
        assert_eq!(
            evaluate_demos(&mut mean, &tasks, 0, &cfg, 4).unwrap(),
            evaluate_demos(&mut mean, &tasks, 2, &cfg, 4).unwrap()
        );
        assert!(evaluate_demos(&mut copy, &tasks[..0], 1, &cfg, 4).unwrap().n == 0);
    }

    #[test]
    fn interval_of_constant_values_is_tight() {
        let i = Interval::of(&[0.5; 10]);
        assert_eq!(i.mean, 0.5);
        assert_eq!(i.half_width, 0.0);
        let j = Interval::of(&[0.0, 1.0]);
        assert!((j.mean - 0.5).abs() < 1e-12 && (j.half_width - 1.96 * 0.5).abs() < 1e-9);
    }

    #[test]
    fn success_rates_count_below_the_threshold_with_a_wilson_interval() {
        let d = [0.01, 0.04, 0.06, 0.2, 0.09];
        let r = SuccessRate::all(&d);
        assert_eq!((r[0].threshold, r[0].rate), (0.05, 0.4));
        assert_eq!((r[1].threshold, r[1].rate), (0.1, 0.8));
        assert!(r[0].low < 0.4 && r[0].high > 0.4 && r[0].low >= 0.0 && r[0].high <= 1.0);
        // Known value: 8 of 10, Wilson 95% [0.490, 0.943].
        let (lo, hi) = wilson(8, 10);
        assert!((lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3, "{lo} {hi}");
        assert_eq!(wilson(0, 20).0, 0.0);
        assert!(SuccessRate::of(&[], 0.05).rate.is_nan());
    }

    #[test]
    fn n_shot_sequences_end_in_the_trial_and_transfer_defeats_copy() {
        let (s, cfg) = held_out_glyphs();
        assert_eq!(
            sample_eval_sequences(&s, Pairing::Same, 2, 6, 9).unwrap(),
            sample_eval_tasks(&s, Pairing::Same, 6, 9).unwrap()
        );
        assert!(sample_eval_sequences(&s, Pairing::Same, 1, 6, 9).is_err());
        let three = sample_eval_sequences(&s, Pairing::Transfer, 3, 30, 9).unwrap();
        assert!(three.iter().all(|q| q.len() == 3));
        let expert = evaluate(&mut ExpertPolicy::default(), &three, &cfg, 9).unwrap();
        assert!(
            expert.one_shot.unwrap().mean < 1e-6,
            "the expert is scored on the trial's own task"
        );
        // Under transfer, replaying a demonstration draws another character: far from the trial's.
        let same = evaluate(
            &mut CopyPolicy::default(),
            &sample_eval_sequences(&s, Pairing::Same, 3, 30, 9).unwrap(),
            &cfg,
            9,
        )
        .unwrap();
        let transfer = evaluate(&mut CopyPolicy::default(), &three, &cfg, 9).unwrap();
        assert!(
            transfer.one_shot.unwrap().mean > 3.0 * same.one_shot.unwrap().mean,
            "{transfer:?} vs {same:?}"
        );
    }
}
