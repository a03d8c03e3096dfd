//! An order-invariant score for `cross` and `transfer` trials: a goal image
//! does not show in which order and direction its strokes were drawn, so the
//! per-step distance to the expert's order charges a policy for what it could
//! not know. The order-free distance of an episode is its mean per-step
//! distance to the task's ink drawn in the best of its candidate orders
//! ([`crate::policies::order_oracle::candidate_orders`]: every permutation and
//! direction of the strokes, or a seeded sample beyond four strokes, plus
//! the expert's own order, so it is never above the per-step distance).
//! It separates "does not infer the dynamics" from "cannot know the order".

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::evaluation::one_shot::Interval;
use crate::evaluation::rollout::{rollout, Actor};
use crate::policies::order_oracle::candidate_orders;
use crate::policies::policy::Policy;
use crate::world::stroke_env::EnvConfig;
use crate::world::task::{Action, Task};

/// The mean per-step distance of `actions` to `task`'s ink in its best order.
pub fn order_free_distance(task: &Task, actions: &[Action], seed: u64) -> Result<f64> {
    let expert = task.expert_actions();
    if actions.len() != expert.len() {
        return Err(Error::ShapeMismatch {
            what: "actions of an order-free score".into(),
            expected: expert.len(),
            got: actions.len(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut orders = candidate_orders(task, &mut rng);
    orders.push(expert);
    let score = |order: &[Action]| -> f64 {
        actions.iter().zip(order).map(|(a, b)| a.xy_distance(b) as f64).sum::<f64>()
            / actions.len().max(1) as f64
    };
    let scores: Vec<f64> = orders.iter().map(|o| score(o)).collect();
    if let Some(bad) = scores.iter().find(|v| !v.is_finite()) {
        return Err(Error::Policy(format!("a non-finite order-free distance {bad}")));
    }
    Ok(scores.into_iter().fold(f64::INFINITY, f64::min))
}

/// [`crate::evaluation::one_shot::evaluate`]'s one-shot trials again (the same seeds, so the same
/// episodes), each scored by [`order_free_distance`] against its own task.
pub fn evaluate_order_free(
    policy: &mut dyn Policy,
    tasks: &[Vec<Task>],
    cfg: &EnvConfig,
    seed: u64,
) -> Result<Interval> {
    let mut out = Vec::with_capacity(tasks.len());
    for (i, seq) in tasks.iter().enumerate() {
        if seq.len() < 2 {
            return Err(Error::ShapeMismatch {
                what: "episode tasks per evaluation sequence (at least)".into(),
                expected: 2,
                got: seq.len(),
            });
        }
        let s = seed.wrapping_add(i as u64);
        let mut actors = vec![Actor::Demonstrator; seq.len() - 1];
        actors.push(Actor::Policy);
        let r = rollout(seq, &actors, policy, cfg, s).map_err(|e| e.at_task(i, s))?;
        let trial = seq.last().expect("checked above");
        out.push(order_free_distance(trial, &r[seq.len() - 1].actions, s)?);
    }
    Ok(Interval::of(&out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::corpus::{Corpus, Split};
    use crate::tasks::task_sampler::{PoolSize, TaskSampler};

    #[test]
    fn the_ink_in_another_order_scores_zero_and_never_more_than_per_step() {
        let corpus = std::sync::Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let cfg = EnvConfig::default();
        let s = TaskSampler::new(corpus, Split::Test, PoolSize::Finite(8), 1, cfg.augment.clone())
            .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut reordered = 0;
        for task in s.pool().unwrap() {
            let expert = task.expert_actions();
            // Every candidate order of the ink scores 0: the order is forgiven.
            for order in candidate_orders(task, &mut rng).iter().take(20) {
                assert!(order_free_distance(task, order, 3).unwrap() < 1e-6);
                reordered += usize::from(order != &expert);
            }
            // A constant action is scored no worse order-free than per step.
            let c = vec![Action { x: 0.5, y: 0.5, lift: 0.0 }; expert.len()];
            let per_step = c.iter().zip(&expert).map(|(a, b)| a.xy_distance(b) as f64).sum::<f64>()
                / expert.len() as f64;
            let free = order_free_distance(task, &c, 3).unwrap();
            assert!(free <= per_step + 1e-12 && free > 0.0);
        }
        assert!(reordered > 0, "some candidates differ from the expert's order");
        let task = &s.pool().unwrap()[0];
        assert!(order_free_distance(task, &[], 0).is_err());
        let nan = vec![Action { x: f32::NAN, y: 0.0, lift: 0.0 }; 50];
        assert!(order_free_distance(task, &nan, 0).is_err(), "NaN is not a score");
    }

    #[test]
    fn the_order_free_one_shot_is_at_most_the_per_step_one() {
        let corpus = std::sync::Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let cfg = EnvConfig::default();
        let s =
            TaskSampler::new(corpus, Split::Test, PoolSize::All, 2, cfg.augment.clone()).unwrap();
        let tasks = crate::evaluation::one_shot::sample_eval_tasks(
            &s,
            crate::tasks::task_sampler::Pairing::Transfer,
            6,
            4,
        )
        .unwrap();
        let mut copy = crate::policies::policy::CopyPolicy::default();
        let per_step = crate::evaluation::one_shot::evaluate(&mut copy, &tasks, &cfg, 4)
            .unwrap()
            .one_shot
            .unwrap();
        let free = evaluate_order_free(&mut copy, &tasks, &cfg, 4).unwrap();
        assert!(free.mean <= per_step.mean + 1e-12 && free.n == 6, "{free:?} {per_step:?}");
    }
}
