//! The policy interface (a policy reads the token stream of a sequence, exactly
//! what the transformer sees) and the simple reference policies of DESIGN
//! section 3: expert, copy and mean. F-PS lives in [`crate::policies::finite_posterior`].

use crate::error::Result;
use crate::world::render::GoalImage;
use crate::world::stroke_env::Observation;
use crate::world::task::{Action, Task};
use serde::{Deserialize, Serialize};

/// An agent that reads a sequence token by token: for each episode the goal
/// image, then one observation per step (answering each with an action), then
/// the END token.
///
/// During a demonstration episode the driver still calls [`Policy::act`] on every
/// step token (so the policy's context grows exactly as in pretraining) but
/// executes the demonstrator's action instead of the answer.
pub trait Policy {
    /// A short name for tables.
    fn name(&self) -> String;

    /// Forgets the context: a new sequence (task) starts.
    fn reset(&mut self) -> Result<()>;

    /// An episode starts with this goal image (the IMG token).
    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()>;

    /// The next action given observation `o_t` (a step token).
    fn act(&mut self, obs: &Observation) -> Result<Action>;

    /// The episode ends; `last` holds `(a_H, p_H, r_H, 1)` (the END token).
    fn end_episode(&mut self, last: &Observation) -> Result<()>;

    /// Reads a whole demonstrated episode (goal image, step tokens `o_1..o_H`, END
    /// token). The default feeds the tokens one by one; a model runtime may
    /// override it to process the episode in one pass (prefill).
    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> Result<()> {
        self.begin_episode(goal)?;
        for o in steps {
            self.act(o)?;
        }
        self.end_episode(end)
    }

    /// True for policies that only make sense after a demonstration (copy): the
    /// evaluation reports no zero-shot figure for them.
    fn needs_demonstration(&self) -> bool {
        false
    }

    /// Oracle hook: the evaluation passes each episode's true task here before the
    /// episode starts. Only the expert and the ceiling models that are given
    /// the true dynamics (`model.dynamics_input`) use it; other learned
    /// policies must ignore it.
    fn observe_task(&mut self, _task: &Task) {}
}

/// A borrowed policy is a policy: wrappers ([`BlankGoal`],
/// the evaluation's `Explore`, ...) can hold `&mut dyn Policy`.
impl<P: Policy + ?Sized> Policy for &mut P {
    fn name(&self) -> String {
        (**self).name()
    }
    fn reset(&mut self) -> Result<()> {
        (**self).reset()
    }
    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
        (**self).begin_episode(goal)
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        (**self).act(obs)
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        (**self).end_episode(last)
    }
    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> Result<()> {
        (**self).observe_episode(goal, steps, end)
    }
    fn needs_demonstration(&self) -> bool {
        (**self).needs_demonstration()
    }
    fn observe_task(&mut self, task: &Task) {
        (**self).observe_task(task)
    }
}

/// A fixed action sequence played from the start of every episode (past its
/// end: the default action). Behind the expert and the mean policy.
#[derive(Debug, Default, Clone)]
struct Replay {
    actions: Vec<Action>,
    t: usize,
}

impl Replay {
    fn restart(&mut self) {
        self.t = 0;
    }

    fn next(&mut self) -> Action {
        let a = self.actions.get(self.t).copied().unwrap_or_default();
        self.t += 1;
        a
    }
}

/// The optimal policy: emits `a*_t` (an oracle; distance 0).
#[derive(Debug, Default, Clone)]
pub struct ExpertPolicy {
    replay: Replay,
}

/// The episode methods of a policy that replays its `replay` field from the
/// start of every episode, whatever it observes.
macro_rules! replayed_episodes {
    () => {
        fn reset(&mut self) -> Result<()> {
            self.replay.restart();
            Ok(())
        }
        fn begin_episode(&mut self, _goal: &GoalImage) -> Result<()> {
            self.replay.restart();
            Ok(())
        }
        fn act(&mut self, _obs: &Observation) -> Result<Action> {
            Ok(self.replay.next())
        }
        fn end_episode(&mut self, _last: &Observation) -> Result<()> {
            Ok(())
        }
    };
}

impl Policy for ExpertPolicy {
    fn name(&self) -> String {
        "expert".into()
    }
    replayed_episodes!();
    fn observe_task(&mut self, task: &Task) {
        self.replay.actions = task.expert_actions();
    }
}

/// Replays the demonstration's actions: the ideal one-shot learner under the
/// `same` pairing. It reads the demonstrated actions back from the token stream
/// (each step token holds the previous action, the END token the last one).
#[derive(Debug, Default, Clone)]
pub struct CopyPolicy {
    episodes: Vec<Vec<Action>>,
    current: Vec<Action>,
    t: usize,
}

impl Policy for CopyPolicy {
    fn name(&self) -> String {
        "copy".into()
    }
    fn reset(&mut self) -> Result<()> {
        self.episodes.clear();
        self.current.clear();
        Ok(())
    }
    fn begin_episode(&mut self, _goal: &GoalImage) -> Result<()> {
        self.current.clear();
        self.t = 0;
        Ok(())
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        if self.t > 0 {
            self.current.push(obs.prev_action);
        }
        let a = self
            .episodes
            .first()
            .and_then(|demo| demo.get(self.t))
            .copied()
            .unwrap_or(Action { x: 0.5, y: 0.5, lift: 1.0 });
        self.t += 1;
        Ok(a)
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        self.current.push(last.prev_action);
        self.episodes.push(std::mem::take(&mut self.current));
        Ok(())
    }
    fn needs_demonstration(&self) -> bool {
        true
    }
}

/// Ignores the context: emits the average expert action at step `t` over a set
/// of tasks (the training pool).
#[derive(Debug, Clone)]
pub struct MeanPolicy {
    replay: Replay,
}

impl MeanPolicy {
    /// The per-step mean of the tasks' expert actions (lift averaged too).
    pub fn from_tasks<'a>(tasks: impl IntoIterator<Item = &'a Task>) -> MeanPolicy {
        let mut sum: Vec<[f64; 3]> = Vec::new();
        let mut n = 0usize;
        for task in tasks {
            let acts = task.expert_actions();
            if sum.is_empty() {
                sum = vec![[0.0; 3]; acts.len()];
            }
            for (s, a) in sum.iter_mut().zip(&acts) {
                s[0] += a.x as f64;
                s[1] += a.y as f64;
                s[2] += a.lift as f64;
            }
            n += 1;
        }
        let n = n.max(1) as f64;
        let mean = sum
            .iter()
            .map(|s| Action { x: (s[0] / n) as f32, y: (s[1] / n) as f32, lift: (s[2] / n) as f32 })
            .collect();
        MeanPolicy { replay: Replay { actions: mean, t: 0 } }
    }

    /// The mean action per step.
    pub fn actions(&self) -> &[Action] {
        &self.replay.actions
    }
}

impl Policy for MeanPolicy {
    fn name(&self) -> String {
        "mean".into()
    }
    replayed_episodes!();
}

/// Wraps a policy so that every reward it reads is replaced by a constant
/// (by default the expert's typical reward under stroke noise). A pretrained
/// model has only seen expert rewards; in closed loop its own rewards are far
/// larger in magnitude, out of its training distribution (DESIGN section 6).
pub struct ConstantReward<P> {
    /// The wrapped policy.
    pub inner: P,
    /// The reward every step token carries.
    pub value: f32,
}

impl<P> ConstantReward<P> {
    /// The expected expert reward under stroke noise `sigma`:
    /// `-E||N(0, sigma^2 I_2)|| = -sigma sqrt(pi / 2)`.
    pub fn expert_value(sigma: f32) -> f32 {
        -sigma * (std::f32::consts::PI / 2.0).sqrt()
    }

    fn fix(&self, obs: &Observation) -> Observation {
        let mut o = *obs;
        if o != Observation::default() {
            o.prev_reward = self.value;
        }
        o
    }
}

impl<P: Policy> Policy for ConstantReward<P> {
    fn name(&self) -> String {
        format!("{} (constant reward)", self.inner.name())
    }
    fn reset(&mut self) -> Result<()> {
        self.inner.reset()
    }
    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
        self.inner.begin_episode(goal)
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        let o = self.fix(obs);
        self.inner.act(&o)
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        let o = self.fix(last);
        self.inner.end_episode(&o)
    }
    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> Result<()> {
        let steps: Vec<Observation> = steps.iter().map(|o| self.fix(o)).collect();
        let end = self.fix(end);
        self.inner.observe_episode(goal, &steps, &end)
    }
    fn needs_demonstration(&self) -> bool {
        self.inner.needs_demonstration()
    }
    fn observe_task(&mut self, task: &Task) {
        self.inner.observe_task(task)
    }
}

/// Which goal images [`BlankGoal`] hides from the policy (the no-goal-image
/// ablation, docs/RESULTS.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GoalBlanking {
    /// The episodes the policy writes (the trial, and the zero-shot rollout);
    /// demonstrations keep theirs. Does the model read the trial's image, or
    /// only the demonstration?
    Trial,
    /// Every episode, demonstrations included: the model sees no image at all.
    All,
}

impl GoalBlanking {
    /// The name used in tables and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            GoalBlanking::Trial => "trial",
            GoalBlanking::All => "all",
        }
    }
}

impl std::str::FromStr for GoalBlanking {
    type Err = crate::error::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "trial" => Ok(GoalBlanking::Trial),
            "all" => Ok(GoalBlanking::All),
            other => Err(crate::error::Error::Config(format!(
                "goal blanking `{other}`: expected `trial` or `all`"
            ))),
        }
    }
}

/// Wraps a policy so that it reads a blank goal image (all zeros, as the
/// renderer's empty canvas) in place of the true one, in the episodes that
/// `which` names. The episodes the policy acts in start with
/// [`Policy::begin_episode`]; demonstrations are read with
/// [`Policy::observe_episode`] (as the evaluation's `run_episode` does).
pub struct BlankGoal<P> {
    /// The wrapped policy.
    pub inner: P,
    /// Which episodes lose their image.
    pub which: GoalBlanking,
}

impl<P: Policy> Policy for BlankGoal<P> {
    fn name(&self) -> String {
        format!("{} (goal image blanked: {})", self.inner.name(), self.which.as_str())
    }
    fn reset(&mut self) -> Result<()> {
        self.inner.reset()
    }
    fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
        self.inner.begin_episode(&GoalImage::blank(goal.size))
    }
    fn act(&mut self, obs: &Observation) -> Result<Action> {
        self.inner.act(obs)
    }
    fn end_episode(&mut self, last: &Observation) -> Result<()> {
        self.inner.end_episode(last)
    }
    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> Result<()> {
        match self.which {
            GoalBlanking::Trial => self.inner.observe_episode(goal, steps, end),
            GoalBlanking::All => {
                self.inner.observe_episode(&GoalImage::blank(goal.size), steps, end)
            }
        }
    }
    fn needs_demonstration(&self) -> bool {
        self.inner.needs_demonstration()
    }
    fn observe_task(&mut self, task: &Task) {
        self.inner.observe_task(task)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Records every reward it reads and the ink of every goal image it is
    /// shown (at the start of the episodes it writes), in order.
    #[derive(Default)]
    struct Recorder {
        rewards: Vec<f32>,
        goals: Vec<f32>,
    }
    impl Policy for Recorder {
        fn name(&self) -> String {
            "rec".into()
        }
        fn reset(&mut self) -> Result<()> {
            Ok(())
        }
        fn begin_episode(&mut self, goal: &GoalImage) -> Result<()> {
            self.goals.push(goal.pixels.iter().sum());
            Ok(())
        }
        fn act(&mut self, obs: &Observation) -> Result<Action> {
            self.rewards.push(obs.prev_reward);
            Ok(Action::default())
        }
        fn end_episode(&mut self, _: &Observation) -> Result<()> {
            Ok(())
        }
    }

    #[test]
    fn blank_goal_hides_the_trial_image_or_every_image() {
        let inked = GoalImage { size: 4, pixels: vec![0.5; 16] };
        let end = Observation::default();
        for (which, expected) in
            [(GoalBlanking::Trial, vec![8.0, 0.0]), (GoalBlanking::All, vec![0.0, 0.0])]
        {
            let mut p = BlankGoal { inner: Recorder::default(), which };
            p.observe_episode(&inked, &[], &end).unwrap(); // a demonstration
            p.begin_episode(&inked).unwrap(); // the trial
            assert_eq!(p.inner.goals, expected, "{which:?}");
        }
        assert_eq!("trial".parse::<GoalBlanking>().unwrap(), GoalBlanking::Trial);
        assert!("none"
            .parse::<GoalBlanking>()
            .unwrap_err()
            .to_string()
            .contains("expected `trial` or `all`"));
    }

    #[test]
    fn constant_reward_replaces_every_reward_but_keeps_the_empty_first_token() {
        let mut p = ConstantReward { inner: Recorder::default(), value: -0.006 };
        p.act(&Observation::default()).unwrap();
        p.act(&Observation { prev_reward: -0.4, time: 0.02, ..Default::default() }).unwrap();
        assert_eq!(p.inner.rewards, vec![0.0, -0.006]);
        assert!((ConstantReward::<Recorder>::expert_value(0.005) + 0.006267).abs() < 1e-5);
    }
}
