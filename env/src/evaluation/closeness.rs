//! How close a policy's actions are to another's (DESIGN section 3): the
//! shadow reads exactly the token stream the acting policy reads, the acting
//! policy's own closed-loop steps included, and at every step where the
//! acting policy chooses an action the distance between the two choices is
//! recorded. Closeness to F-PS measures how Bayesian over the training tasks a
//! model is; closeness to copy, how much it learned from the context.

use crate::error::Result;
use crate::policies::policy::Policy;
use crate::world::render::GoalImage;
use crate::world::stroke_env::Observation;
use crate::world::task::{Action, Task};

/// A policy acting, with another one reading along.
pub struct Shadowed<'a> {
    /// The policy whose actions are executed.
    pub main: &'a mut dyn Policy,
    /// The policy compared with it.
    pub shadow: &'a mut dyn Policy,
    distances: Vec<f64>,
}

impl<'a> Shadowed<'a> {
    /// `main` acts; `shadow` is compared.
    pub fn new(main: &'a mut dyn Policy, shadow: &'a mut dyn Policy) -> Self {
        Self { main, shadow, distances: Vec::new() }
    }

    /// The (x, y) distance between the two policies' actions at every acting step so far.
    pub fn distances(&self) -> &[f64] {
        &self.distances
    }
}

impl Policy for Shadowed<'_> {
    fn name(&self) -> String {
        self.main.name()
    }

    fn reset(&mut self) -> Result<()> {
        self.main.reset()?;
        self.shadow.reset()
    }

    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
        self.main.begin_episode(goal)?;
        self.shadow.begin_episode(goal)
    }

    fn act(&mut self, obs: &Observation) -> Result<Action> {
        let a = self.main.act(obs)?;
        let b = self.shadow.act(obs)?;
        self.distances.push(a.xy_distance(&b) as f64);
        Ok(a)
    }

    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        self.main.end_episode(last)?;
        self.shadow.end_episode(last)
    }

    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> Result<()> {
        self.main.observe_episode(goal, steps, end)?;
        self.shadow.observe_episode(goal, steps, end)
    }

    fn needs_demonstration(&self) -> bool {
        self.main.needs_demonstration()
    }

    fn observe_task(&mut self, task: &Task) {
        self.main.observe_task(task);
        self.shadow.observe_task(task);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::corpus::{Corpus, Split};
    use crate::evaluation::one_shot::{evaluate_demos, sample_eval_tasks};
    use crate::policies::policy::{CopyPolicy, MeanPolicy};
    use crate::tasks::task_sampler::{Pairing, PoolSize, TaskSampler};
    use crate::world::stroke_env::EnvConfig;

    #[test]
    fn a_policy_is_at_distance_zero_from_itself_and_not_from_another() {
        let corpus = std::sync::Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let cfg = EnvConfig::default();
        let s =
            TaskSampler::new(corpus, Split::Test, PoolSize::All, 2, cfg.augment.clone()).unwrap();
        let tasks = sample_eval_tasks(&s, Pairing::Same, 4, 2).unwrap();
        let (mut a, mut b) = (CopyPolicy::default(), CopyPolicy::default());
        let alone = evaluate_demos(&mut CopyPolicy::default(), &tasks, 1, &cfg, 2).unwrap();
        let mut sh = Shadowed::new(&mut a, &mut b);
        let with = evaluate_demos(&mut sh, &tasks, 1, &cfg, 2).unwrap();
        assert_eq!(alone, with, "the shadow does not change what happens");
        assert_eq!(sh.distances().len(), 4 * 50, "one distance per acting step");
        assert!(sh.distances().iter().all(|&d| d == 0.0));
        let mut mean = MeanPolicy::from_tasks(tasks.iter().map(|t| &t[0]));
        let mut copy = CopyPolicy::default();
        let mut sh = Shadowed::new(&mut copy, &mut mean);
        evaluate_demos(&mut sh, &tasks, 1, &cfg, 2).unwrap();
        assert!(sh.distances().iter().sum::<f64>() > 1.0);
    }
}
