//! The pretraining sequence builder: batches of K-episode expert sequences as
//! flat `f32` buffers.
//!
//! # Shapes (row-major)
//! - `images`:  `(B, K, S, S)`: episode `k`'s goal image (with noise).
//! - `steps`:   `(B, K, H + 1, OBS_DIM)`: episode `k`'s step tokens `o_1..o_H`,
//!   then its END token `(a_H, p_H, r_H, 1)`, features in
//!   [`crate::world::stroke_env::OBS_LAYOUT`] order.
//! - `targets`: `(B, K, H, ACTION_DIM)`: the clean expert actions `a*_1..a*_H`
//!   (in the trial, the [`TrialPolicy`]'s actions).
//! - `mask`:    `(B, K, H)`: 1 where a target exists (every step of expert data).
//! - `dynamics`: `(B, K, DYNAMICS_DIM)`: episode `k`'s true dynamics
//!   ([`crate::world::geometry::Dynamics::features`]), read only by ceiling models.
//!
//! The model's token order is `[IMG_1, o_1..o_H, END_1, IMG_2, ..., END_K]`:
//! `K (H + 2)` tokens, of which the `o_t` tokens predict `a*_t`.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::policies::order_oracle::OrderOracle;
use crate::policies::policy::GoalBlanking;
use crate::policies::policy::Policy;
use crate::pretraining::context::Context;
use crate::tasks::task_sampler::{Pairing, TaskSampler};
use crate::world::geometry::DYNAMICS_DIM;
use crate::world::stroke_env::Observation;
use crate::world::stroke_env::{EnvConfig, StrokeEnv, ACTION_DIM, OBS_DIM};
use crate::world::task::{Action, Task};

/// How sequences are assembled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SequenceConfig {
    /// Episodes per sequence K. Default 2.
    pub episodes: usize,
    /// How later episodes relate to the first. Default `same`.
    pub pairing: Pairing,
    /// Extra noise on the executed actions of training sequences, against
    /// closed-loop drift (DESIGN section 6): each episode draws a deviation
    /// uniformly from `[0, input_noise_max]` and adds Gaussian noise of that
    /// deviation to every action it executes, on top of the stroke noise.
    /// Targets stay the clean expert actions, and the pen positions and
    /// rewards the tokens hold follow from the noisy actions, so the model
    /// sees the off-expert inputs its own errors produce and learns the
    /// expert's action from them. Default 0 (off; the batch is then the same,
    /// seed for seed, as without this option).
    pub input_noise_max: f32,
    /// Experimental (docs/USAGE.md, "Experimental settings"). Train without
    /// goal images (the no-goal-image ablation,
    /// docs/RESULTS.md): `"all"` blanks every episode's image, `"trial"` the last
    /// episode's only, so the model must write it from the demonstrations.
    /// The random stream is unchanged, so the batches are otherwise the same
    /// seed for seed. Default none.
    pub blank_goal: Option<GoalBlanking>,
    /// Who acts in the last episode (the trial): the expert, or a policy
    /// that searches the drawing order by reward. The
    /// trial's targets are then that policy's actions and its executed
    /// actions (with the noise above) and rewards fill the step tokens, so
    /// the model learns to commit to a stroke, read the reward, and correct.
    /// Earlier episodes stay expert demonstrations. Default `expert`.
    pub trial_policy: TrialPolicy,
    /// With `trial_policy = "model"`: the share of each batch's sequences
    /// (the first `round(share B)`) whose trial the model plays; the others
    /// keep the expert's. In `[0, 1]`, default 1.
    pub model_trial_share: f32,
    /// Where a sequence's earlier episodes come from: expert demonstrations
    /// (default), or the model's own attempts at the same task
    /// ([`Context::Attempts`], learning from rewards: every episode is played
    /// by the model being trained, [`SequenceBuilder::replay_episode`]). The
    /// attempts context needs `pairing = "same"` and the expert trial policy
    /// (the trainer plays every episode itself).
    pub context: Context,
    /// Exploration in the attempts context: each played episode draws a
    /// deviation uniformly from `[0, attempt_noise_max]` and adds Gaussian
    /// noise of that deviation to every action it executes (the step tokens
    /// hold the executed actions and their rewards). Default 0 (off). The
    /// bound of a draw, where an evaluation's `attempt_noise` is one fixed
    /// deviation; files and overrides that name it `attempt_noise` (its
    /// name before) are read as this.
    #[serde(alias = "attempt_noise")]
    pub attempt_noise_max: f32,
    /// Who plays the attempts after the first in the attempts context: the
    /// model itself, every attempt targeting the expert (`model`, default),
    /// or a probing teacher that the model learns to imitate
    /// ([`AttemptTeacher::Trilateration`], `crate::pretraining::probe_teacher`).
    pub attempt_teacher: AttemptTeacher,
    /// The teacher's first probe: this far to the right of the first
    /// attempt's executed point, in action space. Default 0.1.
    pub probe_step: f32,
    /// The deviation of Gaussian noise on the teacher's executed probes
    /// (their targets stay clean), so that the later attempts learn from
    /// probes a little off where the teacher put them, as the model's own
    /// will be. Default 0.02.
    pub probe_noise: f32,
}

/// Who plays the attempts after the first in the attempts context.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AttemptTeacher {
    /// The model, with the exploration noise of `attempt_noise_max`; every
    /// attempt's target is the expert.
    #[default]
    Model,
    /// Attempts 2 and 3 are the probes of
    /// [`crate::pretraining::probe_teacher::probe_point`] around the model's
    /// own first attempt, executed by the teacher (with `probe_noise`) and
    /// targeted; the model plays attempt 1 and attempts 4 on, which target
    /// the expert.
    Trilateration,
    /// The same targets, but the model executes its own attempts 2 and 3
    /// (with the `attempt_noise_max` exploration) and the teacher only labels
    /// them, from the circles the attempts before them actually drew (in
    /// the manner of DAgger): the later attempts then learn from the probes
    /// the model really plays, not the teacher's.
    TrilaterationLabels,
    /// Attempts 2 and 3 are `reward-continuity`'s path
    /// ([`crate::policies::continuity_oracle`]): from the circles of the
    /// attempts before, the goal image the attempt is shown and the task's
    /// dynamics (which the model can fit to its own pens), a Viterbi pass
    /// over each step's candidates; executed by the teacher (with
    /// `probe_noise`) and targeted. Where trilateration probes blindly, this
    /// teacher's attempt 2 is already its best guess from one attempt, so
    /// that the curve can fall at every attempt.
    Continuity,
    /// Attempt 2 is the continuity teacher's best guess from attempt 1 (as
    /// [`AttemptTeacher::Continuity`]) and attempt 3 the trilateration
    /// probe where the circles of attempts 1 and 2 meet (as
    /// [`AttemptTeacher::Trilateration`]), both executed by the teacher
    /// and targeted: attempt 2 improves on attempt 1 instead of probing
    /// blindly, and attempt 4 still solves from three circles, not by
    /// repeating a nearly exact attempt 3 (which the continuity teacher's
    /// attempt 3 is, and the model's own, at evaluation, is not).
    ContinuityThenProbe,
    /// Attempt 2 is the model's own guess from attempt 1, executed (with the
    /// `attempt_noise_max` exploration) and targeted at the expert, as an
    /// imitation-trained attempt is; attempt 3 is the trilateration probe
    /// where the circles attempts 1 and 2 actually drew meet, executed by
    /// the teacher (with `probe_noise`) and targeted. Where the continuity
    /// teachers ask the model to imitate a Viterbi pass, this one asks only
    /// for the expert's point at attempt 2 (imitation's attempt 2 falls to
    /// about 0.75x attempt 1) and keeps the probe that lets attempt 4 solve
    /// from three circles.
    GuessThenProbe,
}

impl AttemptTeacher {
    /// The name a config gives it.
    pub fn name(&self) -> &'static str {
        match self {
            AttemptTeacher::Model => "model",
            AttemptTeacher::Trilateration => "trilateration",
            AttemptTeacher::TrilaterationLabels => "trilateration-labels",
            AttemptTeacher::Continuity => "continuity",
            AttemptTeacher::ContinuityThenProbe => "continuity-then-probe",
            AttemptTeacher::GuessThenProbe => "guess-then-probe",
        }
    }
}

/// Who acts in a training sequence's last episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrialPolicy {
    /// The expert: the trial is a demonstration like the others.
    #[default]
    Expert,
    /// Experimental (docs/USAGE.md, "Experimental settings").
    /// [`crate::policies::order_oracle::OrderOracle::canonical`]: told the trial's ink and dynamics,
    /// it searches the stroke order by reward, deterministically; a model can
    /// learn it from the image, the demonstrations and its rewards.
    OrderSearch,
    /// The model being trained (on-policy training): the
    /// trainer plays each batch's trials with the current weights, closed
    /// loop, its actions executed as they are, and the targets are the
    /// expert's actions, the points the rewards measure
    /// ([`SequenceBuilder::replay_trials`]). The squared-error optimum on
    /// the model's own histories is the best guess given what its own
    /// actions and rewards have revealed, so the rewards of its mistakes are
    /// in its training data. The builder alone writes the expert's trial.
    Model,
}

/// What one episode of a sequence was built from, so that another actor can
/// play it again ([`SequenceBuilder::replay_episode`]).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSetup {
    /// The episode's task.
    pub task: Task,
    /// The seed its episode was reset with (the goal image's noise).
    pub reset_seed: u64,
    /// The deviation of the noise added to a replay's executed actions
    /// ([`SequenceConfig::attempt_noise_max`]; 0 outside the attempts context).
    pub noise_sd: f32,
    /// The seed of that noise.
    pub noise_seed: u64,
}

impl EpisodeSetup {
    /// The standard normal draws behind a replay's noise, `(x, y)` per step
    /// for `horizon` steps: a replay executes `action + noise_sd * draw`.
    /// Empty when `noise_sd` is 0 (no draw is made). A policy gradient on
    /// the noise's scale needs them again after the replay.
    pub fn noise_draws(&self, horizon: usize) -> Vec<[f32; 2]> {
        if self.noise_sd <= 0.0 {
            return Vec::new();
        }
        let mut rng =
            <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(self.noise_seed);
        (0..horizon)
            .map(|_| [StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng)])
            .collect()
    }
}

impl Default for SequenceConfig {
    fn default() -> Self {
        Self {
            episodes: 2,
            pairing: Pairing::Same,
            input_noise_max: 0.0,
            blank_goal: None,
            trial_policy: TrialPolicy::Expert,
            model_trial_share: 1.0,
            context: Context::Demonstrations,
            attempt_noise_max: 0.0,
            attempt_teacher: AttemptTeacher::Model,
            probe_step: 0.1,
            probe_noise: 0.02,
        }
    }
}

impl SequenceConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        if self.episodes == 0 || self.episodes > 16 {
            return Err(Error::Config(format!(
                "episodes per sequence must be in 1..=16, got {}",
                self.episodes
            )));
        }
        if !(self.input_noise_max.is_finite() && (0.0..=1.0).contains(&self.input_noise_max)) {
            return Err(Error::Config(format!(
                "input_noise_max must be in [0, 1], got {}",
                self.input_noise_max
            )));
        }
        if !(self.attempt_noise_max.is_finite() && (0.0..=1.0).contains(&self.attempt_noise_max)) {
            return Err(Error::Config(format!(
                "attempt_noise_max must be in [0, 1], got {}",
                self.attempt_noise_max
            )));
        }
        if self.context == Context::Attempts {
            if self.pairing != Pairing::Same {
                return Err(Error::Config(format!(
                    "context = \"attempts\" repeats one task in every episode: it needs pairing = \"same\", got {:?}",
                    self.pairing.to_string()
                )));
            }
            if self.trial_policy != TrialPolicy::Expert {
                return Err(Error::Config(
                    "context = \"attempts\" plays every episode with the model: trial_policy must stay \"expert\"".into(),
                ));
            }
            if self.attempt_teacher != AttemptTeacher::Model && self.episodes < 4 {
                return Err(Error::Config(format!(
                    "attempt_teacher = \"{}\" plays attempts 2 and 3 and needs an attempt of the model's after them: episodes must be at least 4, got {}",
                    self.attempt_teacher.name(),
                    self.episodes
                )));
            }
        } else if self.attempt_noise_max > 0.0 {
            return Err(Error::Config(
                "attempt_noise_max is the exploration of context = \"attempts\"; it has no effect on demonstrations".into(),
            ));
        }
        if self.attempt_teacher != AttemptTeacher::Model && self.context != Context::Attempts {
            return Err(Error::Config(
                "attempt_teacher plays the attempts of context = \"attempts\"; it has no effect on demonstrations".into(),
            ));
        }
        if !(self.probe_step.is_finite() && self.probe_step > 0.0 && self.probe_step <= 1.0) {
            return Err(Error::Config(format!(
                "probe_step must be in (0, 1], got {}",
                self.probe_step
            )));
        }
        if !(self.probe_noise.is_finite() && (0.0..=0.1).contains(&self.probe_noise)) {
            return Err(Error::Config(format!(
                "probe_noise must be in [0, 0.1], got {}",
                self.probe_noise
            )));
        }
        if !(self.model_trial_share.is_finite() && (0.0..=1.0).contains(&self.model_trial_share)) {
            return Err(Error::Config(format!(
                "model_trial_share must be in [0, 1], got {}",
                self.model_trial_share
            )));
        }
        Ok(())
    }
}

/// The sequences of a batch of `batch` whose trials the model plays
/// ([`TrialPolicy::Model`] with [`SequenceConfig::model_trial_share`] =
/// `share`): the first `round(share B)`.
pub fn played_sequences(batch: usize, share: f32) -> Vec<usize> {
    let n = ((share.clamp(0.0, 1.0) * batch as f32).round() as usize).min(batch);
    (0..n).collect()
}

/// A batch of sequences (see the module docs for the shapes).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Batch {
    /// B.
    pub batch: usize,
    /// K.
    pub episodes: usize,
    /// H.
    pub horizon: usize,
    /// S.
    pub image_size: usize,
    /// `(B, K, S, S)`.
    pub images: Vec<f32>,
    /// `(B, K, H + 1, OBS_DIM)`.
    pub steps: Vec<f32>,
    /// `(B, K, H, ACTION_DIM)`.
    pub targets: Vec<f32>,
    /// `(B, K, H)`.
    pub mask: Vec<f32>,
    /// `(B, K, DYNAMICS_DIM)`.
    pub dynamics: Vec<f32>,
    /// What each episode was built from, `(B, K)` of them.
    pub setups: Vec<EpisodeSetup>,
}

impl Batch {
    /// What sequence `b`'s trial (its last episode) was built from.
    ///
    /// # Panics
    /// When `b` is not in the batch.
    pub fn trial(&self, b: usize) -> &EpisodeSetup {
        &self.setups[b * self.episodes + self.episodes - 1]
    }
}

/// Builds batches of expert sequences from a task sampler.
#[derive(Debug, Clone)]
pub struct SequenceBuilder {
    sampler: TaskSampler,
    env: EnvConfig,
    seq: SequenceConfig,
}

impl SequenceBuilder {
    /// A builder; checks that the configs agree.
    pub fn new(
        sampler: TaskSampler,
        env: EnvConfig,
        seq: SequenceConfig,
    ) -> Result<SequenceBuilder> {
        env.validate()?;
        seq.validate()?;
        if sampler.corpus().horizon() != env.horizon {
            return Err(Error::ShapeMismatch {
                what: "corpus horizon".into(),
                expected: env.horizon,
                got: sampler.corpus().horizon(),
            });
        }
        Ok(SequenceBuilder { sampler, env, seq })
    }

    /// The environment settings.
    pub fn env_config(&self) -> &EnvConfig {
        &self.env
    }

    /// The sequence settings.
    pub fn sequence_config(&self) -> &SequenceConfig {
        &self.seq
    }

    /// The task sampler.
    pub fn sampler(&self) -> &TaskSampler {
        &self.sampler
    }

    /// Tokens per sequence, `K (H + 2)`.
    pub fn tokens_per_sequence(&self) -> usize {
        self.seq.episodes * (self.env.horizon + 2)
    }

    /// A new batch of `batch` sequences.
    pub fn build(&self, batch: usize, rng: &mut impl Rng) -> Result<Batch> {
        let mut out = Batch::default();
        self.fill(&mut out, batch, rng)?;
        Ok(out)
    }

    /// Refills `out` with `batch` sequences, reusing its buffers.
    pub fn fill(&self, out: &mut Batch, batch: usize, rng: &mut impl Rng) -> Result<()> {
        let (k, h, s) = (self.seq.episodes, self.env.horizon, self.env.image_size);
        out.batch = batch;
        out.episodes = k;
        out.horizon = h;
        out.image_size = s;
        out.images.resize(batch * k * s * s, 0.0);
        out.steps.resize(batch * k * (h + 1) * OBS_DIM, 0.0);
        out.targets.resize(batch * k * h * ACTION_DIM, 0.0);
        out.mask.clear();
        out.mask.resize(batch * k * h, 1.0);
        out.dynamics.resize(batch * k * DYNAMICS_DIM, 0.0);
        out.setups.clear();
        let sigma = self.env.augment.stroke_noise;
        for b in 0..batch {
            let task = self.sampler.sample(rng)?;
            let tasks = self.sampler.episode_tasks(&task, self.seq.pairing, k, rng)?;
            let mut env: Option<StrokeEnv> = None;
            for (e, t) in tasks.into_iter().enumerate() {
                // Same pairing: one env (one clean render) serves every episode.
                if env.as_ref().is_none_or(|en| en.task() != &t) {
                    env = Some(StrokeEnv::new(t, self.env.clone())?);
                }
                let env = env.as_mut().expect("set just above");
                let seq_ep = b * k + e;
                out.dynamics[seq_ep * DYNAMICS_DIM..(seq_ep + 1) * DYNAMICS_DIM]
                    .copy_from_slice(&env.task().dynamics.features());
                let reset_seed = rng.gen();
                // Drawn only in the attempts context: other batches keep their random stream.
                let (mut noise_sd, mut noise_seed) = match self.seq.context {
                    Context::Attempts if self.seq.attempt_noise_max > 0.0 => {
                        (rng.gen_range(0.0..=self.seq.attempt_noise_max), rng.gen())
                    }
                    _ => (0.0, 0),
                };
                if self.teacher_plays(e) {
                    // The teacher's probes carry their own small noise; the draws
                    // above stay made, so the random stream is the model-played one's.
                    noise_sd = self.seq.probe_noise;
                    if self.seq.attempt_noise_max == 0.0 {
                        noise_seed = crate::world::seed::PROBE_NOISE.at(reset_seed, e as u64);
                    }
                }
                out.setups.push(EpisodeSetup {
                    task: env.task().clone(),
                    reset_seed,
                    noise_sd,
                    noise_seed,
                });
                let (start, _) = env.reset(reset_seed);
                let image = &mut out.images[seq_ep * s * s..(seq_ep + 1) * s * s];
                match self.seq.blank_goal {
                    Some(GoalBlanking::All) => image.fill(0.0),
                    Some(GoalBlanking::Trial) if e + 1 == k => image.fill(0.0),
                    _ => image.copy_from_slice(&start.goal.pixels),
                }
                let steps =
                    &mut out.steps[seq_ep * (h + 1) * OBS_DIM..(seq_ep + 1) * (h + 1) * OBS_DIM];
                let targets =
                    &mut out.targets[seq_ep * h * ACTION_DIM..(seq_ep + 1) * h * ACTION_DIM];
                let mut obs = start.obs;
                let extra = if self.seq.input_noise_max > 0.0 {
                    rng.gen_range(0.0..=self.seq.input_noise_max)
                } else {
                    0.0
                };
                let mut teacher = match self.seq.trial_policy {
                    TrialPolicy::OrderSearch if e + 1 == k => {
                        let mut o = OrderOracle::canonical(rng.gen());
                        o.observe_task(env.task());
                        o.begin_episode(&start.goal)?;
                        Some(o)
                    }
                    _ => None,
                };
                for t in 0..h {
                    steps[t * OBS_DIM..(t + 1) * OBS_DIM].copy_from_slice(&obs.to_features());
                    let target = match teacher.as_mut() {
                        Some(o) => o.act(&obs)?,
                        None => env.expert_actions()[t],
                    };
                    targets[t * ACTION_DIM..(t + 1) * ACTION_DIM]
                        .copy_from_slice(&target.to_array());
                    let mut action = target;
                    for sd in [sigma, extra] {
                        if sd > 0.0 {
                            let nx: f32 = StandardNormal.sample(rng);
                            let ny: f32 = StandardNormal.sample(rng);
                            action = Action {
                                x: action.x + sd * nx,
                                y: action.y + sd * ny,
                                lift: action.lift,
                            };
                        }
                    }
                    obs = env.step(&action)?.obs;
                }
                steps[h * OBS_DIM..(h + 1) * OBS_DIM].copy_from_slice(&obs.to_features());
            }
        }
        Ok(())
    }

    /// Plays the trials of the sequences `seqs` of `batch` again with `act`
    /// choosing the executed actions ([`TrialPolicy::Model`]): as
    /// [`Self::replay_episode`] on the last episode, the actions executed as
    /// they are (no noise: the closed loop of an evaluation).
    pub fn replay_trials(
        &self,
        batch: &mut Batch,
        seqs: &[usize],
        act: &mut dyn FnMut(usize, &[Observation]) -> Result<Vec<Action>>,
    ) -> Result<()> {
        let last = batch.episodes.checked_sub(1).ok_or_else(|| {
            Error::Config("a batch without episodes has no trial to replay".into())
        })?;
        self.replay(batch, seqs, last, false, act)
    }

    /// Plays episode `e` of the sequences `seqs` of `batch` again with `act`
    /// choosing the actions, all of them a step at a time: `act(t, obs)` gets
    /// the observation of step `t` of each listed sequence, in order, and
    /// returns their actions. Each is executed with the episode's replay noise
    /// ([`EpisodeSetup::noise_sd`], 0 outside the attempts context). The
    /// episode's step tokens (its END token included) then hold the executed
    /// actions, their pen positions and rewards, and its targets are the
    /// expert's actions (the points the rewards measure); images, mask and
    /// the other episodes are unchanged. Replaying episodes in order, each
    /// after the model has read the ones before, is the attempts context.
    ///
    /// With the probing teacher ([`AttemptTeacher::Trilateration`]), episodes
    /// 1 and 2 execute the teacher's points instead of `act`'s actions, and
    /// those points are their targets; `act` still sees every observation
    /// (a model's cache then holds the tokens as played). With
    /// [`AttemptTeacher::TrilaterationLabels`] `act`'s actions are executed
    /// and the teacher's points are only the targets.
    pub fn replay_episode(
        &self,
        batch: &mut Batch,
        seqs: &[usize],
        e: usize,
        act: &mut dyn FnMut(usize, &[Observation]) -> Result<Vec<Action>>,
    ) -> Result<()> {
        self.replay(batch, seqs, e, true, act)
    }

    /// Whether episode `e` of this builder's sequences is executed by the
    /// probing teacher (`attempt_teacher = "trilateration"`), whatever the
    /// model answers: its tokens then do not depend on the model's actions,
    /// so a player may read the episode in one pass after
    /// [`SequenceBuilder::replay_episode`] (with any actions).
    pub fn teacher_plays(&self, e: usize) -> bool {
        self.probes(e)
            && matches!(
                self.seq.attempt_teacher,
                AttemptTeacher::Trilateration
                    | AttemptTeacher::Continuity
                    | AttemptTeacher::ContinuityThenProbe
                    | AttemptTeacher::GuessThenProbe
            )
    }

    /// The continuity teacher's path for episode `e` of sequence `b`, from
    /// the executed points and rewards of the episodes before it, the
    /// episode's goal image and its task's dynamics.
    fn continuity_path(&self, batch: &Batch, b: usize, e: usize) -> Vec<[f64; 2]> {
        use crate::policies::reward_oracles::Circle;
        let (k, h, s) = (batch.episodes, batch.horizon, batch.image_size);
        let circles: Vec<Vec<Circle>> = (0..h)
            .map(|t| {
                (0..e)
                    .map(|j| {
                        let at = ((b * k + j) * (h + 1) + t + 1) * OBS_DIM;
                        let f = &batch.steps[at..at + OBS_DIM];
                        Circle { centre: [f[0] as f64, f[1] as f64], radius: -(f[5] as f64) }
                    })
                    .collect()
            })
            .collect();
        let goal = crate::world::render::GoalImage {
            size: s,
            pixels: batch.images[(b * k + e) * s * s..][..s * s].to_vec(),
        };
        crate::pretraining::probe_teacher::continuity_path(
            &circles,
            &goal,
            &batch.setups[b * k + e].task.dynamics,
        )
    }

    /// Whether the probing teacher plays episode `e` of this builder's sequences.
    fn probes(&self, e: usize) -> bool {
        let episodes = match self.seq.attempt_teacher {
            AttemptTeacher::Model => return false,
            // Attempt 2 is the model's own guess; only attempt 3 probes.
            AttemptTeacher::GuessThenProbe => 2..=2,
            _ => crate::pretraining::probe_teacher::PROBE_EPISODES,
        };
        self.seq.context == Context::Attempts && episodes.contains(&e)
    }

    /// The teacher's action at step `t` of episode `e` of sequence `b`, from
    /// the executed points and rewards of the episodes before it (their step
    /// tokens: step `t`'s action and reward are in token `t + 1`, or END).
    fn probe_action(&self, batch: &Batch, b: usize, e: usize, t: usize, expert: Action) -> Action {
        let (k, h) = (batch.episodes, batch.horizon);
        let earlier: Vec<([f32; 2], f32)> = (0..e)
            .map(|j| {
                let at = ((b * k + j) * (h + 1) + t + 1) * OBS_DIM;
                let f = &batch.steps[at..at + OBS_DIM];
                ([f[0], f[1]], -f[5])
            })
            .collect();
        match crate::pretraining::probe_teacher::probe_point(&earlier, self.seq.probe_step) {
            Some([x, y]) => Action { x, y, lift: expert.lift },
            None => expert,
        }
    }

    fn replay(
        &self,
        batch: &mut Batch,
        seqs: &[usize],
        e: usize,
        noisy: bool,
        act: &mut dyn FnMut(usize, &[Observation]) -> Result<Vec<Action>>,
    ) -> Result<()> {
        let (k, h) = (batch.episodes, batch.horizon);
        if batch.setups.len() != batch.batch * k {
            return Err(Error::ShapeMismatch {
                what: "episode setups in the batch".into(),
                expected: batch.batch * k,
                got: batch.setups.len(),
            });
        }
        if e >= k {
            return Err(Error::Config(format!("episode {e} is not in a sequence of {k}")));
        }
        if let Some(&bad) = seqs.iter().find(|&&b| b >= batch.batch) {
            return Err(Error::Config(format!(
                "sequence {bad} is not in a batch of {}",
                batch.batch
            )));
        }
        let episode = |b: usize| b * k + e;
        let probe = self.probes(e);
        let guesses = match self.seq.attempt_teacher {
            AttemptTeacher::Continuity => true,
            AttemptTeacher::ContinuityThenProbe => e == 1,
            _ => false,
        };
        let paths: Vec<Vec<[f64; 2]>> = if probe && guesses {
            seqs.iter().map(|&b| self.continuity_path(batch, b, e)).collect()
        } else {
            Vec::new()
        };
        let mut envs = Vec::with_capacity(seqs.len());
        let mut obs = Vec::with_capacity(seqs.len());
        let mut noise = Vec::with_capacity(seqs.len());
        for &b in seqs {
            let setup = &batch.setups[episode(b)];
            let mut env = StrokeEnv::new(setup.task.clone(), self.env.clone())?;
            obs.push(env.reset(setup.reset_seed).0.obs);
            envs.push(env);
            let draws = if noisy { setup.noise_draws(h) } else { Vec::new() };
            noise.push((setup.noise_sd, draws));
        }
        for t in 0..h {
            for (&b, o) in seqs.iter().zip(&obs) {
                let at = (episode(b) * (h + 1) + t) * OBS_DIM;
                batch.steps[at..at + OBS_DIM].copy_from_slice(&o.to_features());
            }
            let actions = act(t, &obs)?;
            if actions.len() != seqs.len() {
                return Err(Error::ShapeMismatch {
                    what: "actions for the replayed episodes".into(),
                    expected: seqs.len(),
                    got: actions.len(),
                });
            }
            for (i, (&b, action)) in seqs.iter().zip(&actions).enumerate() {
                let at = (episode(b) * h + t) * ACTION_DIM;
                let expert = envs[i].expert_actions()[t];
                let teacher = match paths.get(i).and_then(|p| p.get(t)) {
                    Some(&[x, y]) => Some(Action { x: x as f32, y: y as f32, lift: expert.lift }),
                    None if probe => Some(self.probe_action(batch, b, e, t, expert)),
                    None => None,
                };
                let target = teacher.unwrap_or(expert);
                batch.targets[at..at + ACTION_DIM].copy_from_slice(&target.to_array());
                let (sd, draws) = &noise[i];
                let mut executed = match self.seq.attempt_teacher {
                    AttemptTeacher::Trilateration
                    | AttemptTeacher::Continuity
                    | AttemptTeacher::ContinuityThenProbe
                    | AttemptTeacher::GuessThenProbe => teacher.unwrap_or(*action),
                    AttemptTeacher::Model | AttemptTeacher::TrilaterationLabels => *action,
                };
                if let Some([nx, ny]) = draws.get(t) {
                    executed.x += sd * nx;
                    executed.y += sd * ny;
                }
                obs[i] = envs[i].step(&executed)?.obs;
            }
        }
        for (&b, o) in seqs.iter().zip(&obs) {
            let at = (episode(b) * (h + 1) + h) * OBS_DIM;
            batch.steps[at..at + OBS_DIM].copy_from_slice(&o.to_features());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::corpus::{Corpus, Split};
    use crate::tasks::task_sampler::PoolSize;
    use rand::SeedableRng;
    use std::sync::Arc;

    #[test]
    fn the_share_picks_the_first_sequences() {
        assert_eq!(played_sequences(32, 1.0).len(), 32);
        assert_eq!(played_sequences(32, 0.5), (0..16).collect::<Vec<_>>());
        assert!(played_sequences(32, 0.0).is_empty());
        assert_eq!(played_sequences(3, 0.5).len(), 2, "rounded");
    }

    fn builder(pairing: Pairing) -> SequenceBuilder {
        builder_with(SequenceConfig { episodes: 2, pairing, ..Default::default() })
    }

    fn builder_with(seq: SequenceConfig) -> SequenceBuilder {
        let corpus = Arc::new(Corpus::synthetic(Default::default(), 50).unwrap());
        let sampler =
            TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, Default::default()).unwrap();
        SequenceBuilder::new(sampler, EnvConfig::default(), seq).unwrap()
    }

    #[test]
    fn an_order_search_trial_targets_the_teacher_and_leaves_the_expert_only_at_guesses() {
        use rand::SeedableRng;
        let build = |trial_policy| {
            let b = builder_with(SequenceConfig {
                episodes: 2,
                pairing: Pairing::Transfer,
                trial_policy,
                ..Default::default()
            });
            b.build(16, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3)).unwrap()
        };
        let (expert, search) = (build(TrialPolicy::Expert), build(TrialPolicy::OrderSearch));
        let (h, a) = (expert.horizon, ACTION_DIM);
        let ep = |b: &Batch, seq: usize, e: usize| {
            b.targets[(seq * 2 + e) * h * a..(seq * 2 + e + 1) * h * a].to_vec()
        };
        let (mut differ, mut steps) = (0, 0);
        for seq in 0..16 {
            // The demonstration's targets are the expert's; the random stream
            // differs after the trial's teacher seed, so compare within a batch.
            let (demo, trial) = (ep(&search, seq, 0), ep(&search, seq, 1));
            assert!(demo.iter().all(|v| v.is_finite()) && trial.iter().all(|v| v.is_finite()));
            // The trial's targets are the teacher's actions: their rewards in
            // the next step tokens are those of the executed (noisy) actions.
            let obs =
                &search.steps[(seq * 2 + 1) * (h + 1) * OBS_DIM..(seq * 2 + 2) * (h + 1) * OBS_DIM];
            for t in 0..h {
                let (x, y) = (trial[t * a], trial[t * a + 1]);
                let (ax, ay, r) = (
                    obs[(t + 1) * OBS_DIM],
                    obs[(t + 1) * OBS_DIM + 1],
                    obs[(t + 1) * OBS_DIM + 5],
                );
                assert!(
                    ((ax - x).powi(2) + (ay - y).powi(2)).sqrt() < 0.05,
                    "the executed action is the target plus noise"
                );
                if r < -0.05 {
                    differ += 1;
                }
                steps += 1;
            }
        }
        // A wrong guess happens at stroke starts only, a few steps in a hundred.
        assert!(differ > 0 && differ * 10 < steps, "{differ} of {steps} steps off the expert");
        assert_eq!(expert.targets.len(), search.targets.len());
    }

    #[test]
    fn a_probing_teacher_plays_attempts_two_and_three_around_the_first_and_targets_them() {
        let seq = SequenceConfig {
            episodes: 4,
            context: Context::Attempts,
            attempt_teacher: AttemptTeacher::Trilateration,
            probe_noise: 0.0,
            ..Default::default()
        };
        let b = builder_with(seq.clone());
        let mut batch = b.build(2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3)).unwrap();
        let (h, k) = (batch.horizon, batch.episodes);
        let guess = Action { x: 0.45, y: 0.55, lift: 0.0 };
        let mut seen = 0;
        for e in 0..k {
            b.replay_episode(&mut batch, &[0, 1], e, &mut |_, obs| {
                seen += 1;
                Ok(vec![guess; obs.len()])
            })
            .unwrap();
        }
        assert_eq!(seen, k * h, "the actor sees every step, the probes' too");
        let token = |b: usize, e: usize, t: usize| {
            let at = ((b * k + e) * (h + 1) + t + 1) * OBS_DIM;
            batch.steps[at..at + OBS_DIM].to_vec()
        };
        let target = |b: usize, e: usize, t: usize| {
            let at = ((b * k + e) * h + t) * ACTION_DIM;
            batch.targets[at..at + ACTION_DIM].to_vec()
        };
        for s in 0..2 {
            let expert = StrokeEnv::new(batch.setups[s * k].task.clone(), b.env_config().clone())
                .unwrap()
                .expert_actions()
                .to_vec();
            for (t, x) in expert.iter().enumerate().take(h) {
                let star = [x.x, x.y];
                // Attempts 1 and 4: the actor's action, the expert's target.
                for e in [0, 3] {
                    assert_eq!(token(s, e, t)[..2], [guess.x, guess.y]);
                    assert_eq!(target(s, e, t), x.to_array().to_vec());
                }
                // Attempt 2: 0.1 to the right of attempt 1, executed and targeted.
                let second = token(s, 1, t);
                assert!((second[0] - guess.x - 0.1).abs() < 1e-6 && second[1] == guess.y);
                assert_eq!(target(s, 1, t)[..2], second[..2]);
                assert_eq!(target(s, 1, t)[2], x.lift, "the lift is the expert's");
                // Attempt 3: where the first two circles meet: the point or its mirror.
                let third = token(s, 2, t);
                let d =
                    |p: [f32; 2]| ((third[0] - p[0]).powi(2) + (third[1] - p[1]).powi(2)).sqrt();
                let mirror = [star[0], 2.0 * guess.y - star[1]];
                assert!(d(star).min(d(mirror)) < 1e-3, "step {t}: {third:?} vs {star:?}");
                assert_eq!(target(s, 2, t)[..2], third[..2]);
                // Every reward is the distance of the executed point to the expert's.
                assert!((third[5] + d(star)).abs() < 1e-5);
            }
        }
        // With probe noise, the executed probes move and their targets do not.
        let noisy = builder_with(SequenceConfig { probe_noise: 0.02, ..seq.clone() });
        let mut nb = noisy.build(2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3)).unwrap();
        for e in 0..k {
            noisy
                .replay_episode(&mut nb, &[0, 1], e, &mut |_, o| Ok(vec![guess; o.len()]))
                .unwrap();
        }
        let at = ((h + 1) + 1) * OBS_DIM; // sequence 0, attempt 2, step 0's action
        let executed = nb.steps[at];
        let aimed = nb.targets[h * ACTION_DIM];
        assert!((aimed - guess.x - 0.1).abs() < 1e-6 && (executed - aimed).abs() > 1e-6);
        assert!((executed - aimed).abs() < 0.1);
        // The teacher needs an attempt of the model's after its probes, and the attempts context.
        assert!(SequenceConfig { episodes: 3, ..seq.clone() }.validate().is_err());
        let demos = SequenceConfig { context: Context::Demonstrations, episodes: 4, ..seq.clone() };
        assert!(demos.validate().is_err());
        assert!(SequenceConfig { probe_step: 0.0, ..seq.clone() }.validate().is_err());
        assert!(SequenceConfig { probe_noise: f32::NAN, ..seq }.validate().is_err());
    }

    #[test]
    fn a_continuity_teacher_writes_its_best_path_from_the_attempts_before() {
        for t in [
            AttemptTeacher::Model,
            AttemptTeacher::Trilateration,
            AttemptTeacher::TrilaterationLabels,
            AttemptTeacher::Continuity,
            AttemptTeacher::ContinuityThenProbe,
            AttemptTeacher::GuessThenProbe,
        ] {
            assert_eq!(serde_json::to_value(t).unwrap(), t.name(), "a config names it so");
        }
        continuity_teacher_attempts(AttemptTeacher::Continuity);
        continuity_teacher_attempts(AttemptTeacher::ContinuityThenProbe);
    }

    /// Attempt 2 (and for [`AttemptTeacher::Continuity`] attempt 3) is the
    /// floor's path; for [`AttemptTeacher::ContinuityThenProbe`] attempt 3
    /// is the probe where the circles of attempts 1 and 2 meet.
    fn continuity_teacher_attempts(teacher: AttemptTeacher) {
        let seq = SequenceConfig {
            episodes: 4,
            context: Context::Attempts,
            attempt_teacher: teacher,
            probe_noise: 0.0,
            ..Default::default()
        };
        let b = builder_with(seq);
        assert!(b.teacher_plays(1) && b.teacher_plays(2) && !b.teacher_plays(3));
        let mut batch = b.build(4, &mut rand_chacha::ChaCha8Rng::seed_from_u64(5)).unwrap();
        let (n, h, k) = (batch.batch, batch.horizon, batch.episodes);
        let experts: Vec<Vec<Action>> = (0..n)
            .map(|s| {
                let env = StrokeEnv::new(batch.setups[s * k].task.clone(), b.env_config().clone());
                env.unwrap().expert_actions().to_vec()
            })
            .collect();
        // Attempt 1 near the ink, as a model's is: the expert's point moved
        // 0.08 in a direction that turns with the step.
        let near = |s: usize, t: usize| {
            let (a, x) = (t as f32 * 0.7, experts[s][t]);
            Action { x: x.x + 0.08 * a.cos(), y: x.y + 0.08 * a.sin(), lift: x.lift }
        };
        let seqs: Vec<usize> = (0..n).collect();
        for e in 0..k {
            b.replay_episode(&mut batch, &seqs, e, &mut |t, _| {
                Ok((0..n).map(|s| near(s, t)).collect())
            })
            .unwrap();
        }
        let executed = |s: usize, e: usize, t: usize| {
            let at = ((s * k + e) * (h + 1) + t + 1) * OBS_DIM;
            [batch.steps[at], batch.steps[at + 1]]
        };
        let target = |s: usize, e: usize, t: usize| {
            let at = ((s * k + e) * h + t) * ACTION_DIM;
            [batch.targets[at], batch.targets[at + 1]]
        };
        let mean_gap = |e: usize| {
            let mut sum = 0.0;
            for (s, expert) in experts.iter().enumerate() {
                for (t, a) in expert.iter().enumerate().take(h) {
                    let [x, y] = executed(s, e, t);
                    sum += ((x - a.x).powi(2) + (y - a.y).powi(2)).sqrt();
                }
            }
            sum / (n * h) as f32
        };
        // Attempts 2 and 3 are the teacher's, executed and targeted; from one
        // attempt's circles its path is already far nearer, from two exact.
        for (s, expert) in experts.iter().enumerate() {
            for (t, a) in expert.iter().enumerate().take(h) {
                for e in [1, 2] {
                    assert_eq!(executed(s, e, t), target(s, e, t), "seq {s} attempt {e} step {t}");
                }
                assert_eq!(target(s, 3, t), [a.x, a.y]);
            }
        }
        let gaps: Vec<f32> = (0..k).map(mean_gap).collect();
        assert!((gaps[0] - 0.08).abs() < 1e-4, "{gaps:?}");
        assert!(gaps[1] < 0.5 * gaps[0], "{gaps:?}");
        assert!((gaps[3] - gaps[0]).abs() < 1e-4, "attempt 4 is the actor's: {gaps:?}");
        if teacher == AttemptTeacher::Continuity {
            assert!(gaps[2] < 0.01, "{gaps:?}");
            return;
        }
        // Attempt 3 on both circles attempts 1 and 2 drew, the probe's choice
        // of their two meeting points.
        for s in 0..n {
            for t in 0..h {
                let circle = |e: usize| {
                    let at = ((s * k + e) * (h + 1) + t + 1) * OBS_DIM;
                    ([batch.steps[at], batch.steps[at + 1]], -batch.steps[at + 5])
                };
                let want =
                    crate::pretraining::probe_teacher::probe_point(&[circle(0), circle(1)], 0.1)
                        .unwrap();
                let got = executed(s, 2, t);
                assert!(
                    (got[0] - want[0]).abs() < 1e-5 && (got[1] - want[1]).abs() < 1e-5,
                    "seq {s} step {t}: {got:?} against {want:?}"
                );
            }
        }
    }

    #[test]
    fn a_guessing_teacher_leaves_attempt_two_to_the_model_and_probes_where_its_circles_meet() {
        let seq = SequenceConfig {
            episodes: 4,
            context: Context::Attempts,
            attempt_teacher: AttemptTeacher::GuessThenProbe,
            attempt_noise_max: 0.0,
            probe_noise: 0.0,
            ..Default::default()
        };
        let b = builder_with(seq);
        assert!(!b.teacher_plays(0) && !b.teacher_plays(1) && b.teacher_plays(2));
        assert!(!b.teacher_plays(3));
        let mut batch = b.build(2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(6)).unwrap();
        let (h, k) = (batch.horizon, batch.episodes);
        // The model plays a different point in every attempt.
        let plays = [[0.45, 0.55], [0.5, 0.5], [0.3, 0.6], [0.2, 0.2]];
        for (e, p) in plays.iter().enumerate() {
            let a = Action { x: p[0], y: p[1], lift: 0.0 };
            b.replay_episode(&mut batch, &[0, 1], e, &mut |_, o| Ok(vec![a; o.len()])).unwrap();
        }
        for s in 0..2 {
            let expert = StrokeEnv::new(batch.setups[s * k].task.clone(), b.env_config().clone())
                .unwrap()
                .expert_actions()
                .to_vec();
            for (t, star) in expert.iter().enumerate().take(h) {
                let token = |e: usize| {
                    let at = ((s * k + e) * (h + 1) + t + 1) * OBS_DIM;
                    batch.steps[at..at + OBS_DIM].to_vec()
                };
                let target =
                    |e: usize| batch.targets[((s * k + e) * h + t) * ACTION_DIM..][..3].to_vec();
                // Attempts 1, 2 and 4: the model's point executed, the expert's targeted.
                for e in [0, 1, 3] {
                    assert_eq!(token(e)[..2], plays[e][..], "attempt {} is the model's", e + 1);
                    assert_eq!(target(e), star.to_array().to_vec());
                }
                // Attempt 3: where the circles attempts 1 and 2 drew meet, executed and targeted.
                let circles = [
                    ([plays[0][0], plays[0][1]], -token(0)[5]),
                    ([plays[1][0], plays[1][1]], -token(1)[5]),
                ];
                let want = crate::pretraining::probe_teacher::probe_point(&circles, 0.1).unwrap();
                let third = token(2);
                assert!((third[0] - want[0]).abs() < 1e-6 && (third[1] - want[1]).abs() < 1e-6);
                assert_eq!(target(2)[..2], third[..2]);
                assert_eq!(target(2)[2], star.lift, "the lift is the expert's");
                // Two circles through the expert's point: the probe is it or its mirror.
                let d =
                    |p: [f32; 2]| ((third[0] - p[0]).powi(2) + (third[1] - p[1]).powi(2)).sqrt();
                let (c0, c1) = (plays[0], plays[1]);
                let (ux, uy) = (c1[0] - c0[0], c1[1] - c0[1]);
                let n = (ux * ux + uy * uy).sqrt();
                let (ux, uy) = (ux / n, uy / n);
                let (px, py) = (star.x - c0[0], star.y - c0[1]);
                let along = px * ux + py * uy;
                let mirror = [c0[0] + 2.0 * along * ux - px, c0[1] + 2.0 * along * uy - py];
                assert!(d([star.x, star.y]).min(d(mirror)) < 1e-3, "step {t}: {third:?}");
            }
        }
    }

    #[test]
    fn a_labelling_teacher_leaves_the_models_probes_executed_and_targets_its_own_points() {
        let seq = SequenceConfig {
            episodes: 4,
            context: Context::Attempts,
            attempt_teacher: AttemptTeacher::TrilaterationLabels,
            ..Default::default()
        };
        let b = builder_with(seq);
        let mut batch = b.build(1, &mut rand_chacha::ChaCha8Rng::seed_from_u64(4)).unwrap();
        let h = batch.horizon;
        // The model plays a different point in every attempt.
        let plays = [[0.45, 0.55], [0.5, 0.5], [0.3, 0.6], [0.2, 0.2]];
        for (e, p) in plays.iter().enumerate() {
            let a = Action { x: p[0], y: p[1], lift: 0.0 };
            b.replay_episode(&mut batch, &[0], e, &mut |_, o| Ok(vec![a; o.len()])).unwrap();
        }
        let expert = StrokeEnv::new(batch.setups[0].task.clone(), b.env_config().clone())
            .unwrap()
            .expert_actions()
            .to_vec();
        for (t, star) in expert.iter().enumerate().take(h) {
            let token = |e: usize| {
                let at = (e * (h + 1) + t + 1) * OBS_DIM;
                batch.steps[at..at + OBS_DIM].to_vec()
            };
            let target = |e: usize| batch.targets[(e * h + t) * ACTION_DIM..][..2].to_vec();
            for (e, p) in plays.iter().enumerate() {
                assert_eq!(token(e)[..2], p[..], "attempt {} executes the model's point", e + 1);
            }
            // Attempt 2's label: 0.1 right of what attempt 1 executed.
            assert!((target(1)[0] - 0.55).abs() < 1e-6 && (target(1)[1] - 0.55).abs() < 1e-6);
            // Attempt 3's label: on both circles attempts 1 and 2 drew, from their executed points.
            let circles = [
                ([plays[0][0], plays[0][1]], -token(0)[5]),
                ([plays[1][0], plays[1][1]], -token(1)[5]),
            ];
            let want = crate::pretraining::probe_teacher::probe_point(&circles, 0.1).unwrap();
            assert_eq!(target(2), want.to_vec());
            assert_eq!(target(3), vec![star.x, star.y], "the trial targets the expert");
        }
    }

    #[test]
    fn a_replayed_trial_holds_the_actors_actions_and_the_experts_targets() {
        let b = builder_with(SequenceConfig {
            episodes: 2,
            pairing: Pairing::Transfer,
            input_noise_max: 0.1,
            ..Default::default()
        });
        let original = b.build(3, &mut rand_chacha::ChaCha8Rng::seed_from_u64(9)).unwrap();
        assert_eq!(original.setups.len(), 6);
        let (h, hs, ha) =
            (original.horizon, (original.horizon + 1) * OBS_DIM, original.horizon * ACTION_DIM);
        let mut replayed = original.clone();
        let constant = Action { x: 0.5, y: 0.4, lift: 0.0 };
        let mut calls = 0;
        b.replay_trials(&mut replayed, &[0, 2], &mut |t, obs| {
            assert_eq!((t, obs.len()), (calls, 2));
            calls += 1;
            Ok(vec![constant; obs.len()])
        })
        .unwrap();
        assert_eq!(calls, h);
        for seq in [0, 2] {
            let ep = seq * 2 + 1;
            let expert = StrokeEnv::new(original.trial(seq).task.clone(), b.env_config().clone())
                .unwrap()
                .expert_actions()
                .to_vec();
            let steps = &replayed.steps[ep * hs..(ep + 1) * hs];
            for t in 0..h {
                let o = &steps[(t + 1) * OBS_DIM..(t + 2) * OBS_DIM];
                assert_eq!(o[..3], [0.5, 0.4, 0.0], "the actor's action, executed as it is");
                assert!(
                    (o[5] + constant.xy_distance(&expert[t])).abs() < 1e-6,
                    "its reward measures it against the expert's point"
                );
                assert_eq!(
                    replayed.targets[ep * ha + t * ACTION_DIM..][..ACTION_DIM],
                    expert[t].to_array()
                );
            }
            assert_eq!(steps[..OBS_DIM], [0.0; OBS_DIM], "o_1 is all zeros");
            // The demonstration is untouched.
            assert_eq!(
                replayed.steps[(ep - 1) * hs..ep * hs],
                original.steps[(ep - 1) * hs..ep * hs]
            );
        }
        // Sequence 1 keeps its trial, and the images are the same.
        assert_eq!(replayed.steps[3 * hs..4 * hs], original.steps[3 * hs..4 * hs]);
        assert_eq!((&replayed.images, &replayed.mask), (&original.images, &original.mask));
        // The expert's own clean actions score 0 and are their own targets.
        let mut by_expert = original.clone();
        let experts: Vec<Vec<Action>> = (0..3)
            .map(|seq| by_expert.trial(seq))
            .map(|s| {
                StrokeEnv::new(s.task.clone(), b.env_config().clone())
                    .unwrap()
                    .expert_actions()
                    .to_vec()
            })
            .collect();
        b.replay_trials(&mut by_expert, &[0, 1, 2], &mut |t, _| {
            Ok(experts.iter().map(|e| e[t]).collect())
        })
        .unwrap();
        assert!((0..3).all(
            |seq| (1..=h).all(|t| by_expert.steps[(seq * 2 + 1) * hs + t * OBS_DIM + 5] == 0.0)
        ));
        // Bad replays are errors, not panics.
        let mut c = original.clone();
        assert!(
            b.replay_trials(&mut c, &[3], &mut |_, o| Ok(vec![constant; o.len()])).is_err(),
            "no sequence 3"
        );
        assert!(b.replay_trials(&mut c, &[0], &mut |_, _| Ok(vec![])).is_err(), "too few actions");
        let nan = Action { x: f32::NAN, ..constant };
        assert!(matches!(
            b.replay_trials(&mut c, &[0], &mut |_, _| Ok(vec![nan])),
            Err(Error::InvalidAction { .. })
        ));
        assert!(SequenceConfig { model_trial_share: 1.5, ..Default::default() }
            .validate()
            .is_err());
    }

    #[test]
    fn attempts_replay_every_episode_of_one_task_with_their_noise() {
        let seq = SequenceConfig {
            episodes: 3,
            context: Context::Attempts,
            attempt_noise_max: 0.2,
            ..Default::default()
        };
        let b = builder_with(seq.clone());
        let original = b.build(4, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1)).unwrap();
        assert_eq!(original.setups.len(), 12);
        for s in 0..4 {
            let setups = &original.setups[s * 3..s * 3 + 3];
            assert!(setups.iter().all(|u| u.task == setups[0].task), "one task per sequence");
            assert!(setups.iter().all(|u| (0.0..=0.2).contains(&u.noise_sd)));
        }
        let (h, hs) = (original.horizon, (original.horizon + 1) * OBS_DIM);
        let mut played = original.clone();
        let constant = Action { x: 0.5, y: 0.4, lift: 0.0 };
        for e in 0..3 {
            b.replay_episode(&mut played, &[0, 1, 2, 3], e, &mut |_, o| {
                Ok(vec![constant; o.len()])
            })
            .unwrap();
        }
        let mut spread = 0.0f64;
        for ep in 0..12 {
            let setup = &played.setups[ep];
            let expert = StrokeEnv::new(setup.task.clone(), b.env_config().clone())
                .unwrap()
                .expert_actions()
                .to_vec();
            assert_eq!(expert.len(), h);
            for (t, want) in expert.iter().enumerate() {
                let o = &played.steps[ep * hs + (t + 1) * OBS_DIM..][..OBS_DIM];
                let executed = Action { x: o[0], y: o[1], lift: o[2] };
                // The executed action carries the episode's noise; its reward measures it.
                assert!((o[5] + executed.xy_distance(want)).abs() < 1e-6);
                spread += executed.xy_distance(&constant) as f64;
                assert_eq!(
                    played.targets[(ep * h + t) * ACTION_DIM..][..ACTION_DIM],
                    want.to_array()
                );
            }
            if setup.noise_sd == 0.0 {
                assert_eq!(played.steps[ep * hs + OBS_DIM..][..2], [0.5, 0.4]);
            }
        }
        let mean_sd: f64 = played.setups.iter().map(|u| u.noise_sd as f64).sum::<f64>() / 12.0;
        // E|N(0, sd^2 I_2)| = sd sqrt(pi / 2).
        let expected = mean_sd * (std::f64::consts::PI / 2.0).sqrt();
        let got = spread / (12 * h) as f64;
        assert!((got - expected).abs() < 0.25 * expected, "noise {got} against {expected}");
        // The same replay twice is the same batch (the noise has its own seed).
        let mut again = original.clone();
        for e in 0..3 {
            b.replay_episode(&mut again, &[0, 1, 2, 3], e, &mut |_, o| Ok(vec![constant; o.len()]))
                .unwrap();
        }
        assert_eq!(again, played);
        assert!(b
            .replay_episode(&mut again, &[0], 3, &mut |_, o| Ok(vec![constant; o.len()]))
            .is_err());
        // The attempts context's settings are checked.
        let bad = |s: SequenceConfig| s.validate().is_err();
        assert!(bad(SequenceConfig { pairing: Pairing::Transfer, ..seq.clone() }));
        assert!(bad(SequenceConfig { trial_policy: TrialPolicy::Model, ..seq.clone() }));
        assert!(bad(SequenceConfig { attempt_noise_max: f32::NAN, ..seq.clone() }));
        assert!(bad(SequenceConfig { context: Context::Demonstrations, ..seq.clone() }));
        // Without noise the random stream is that of the demonstrations context.
        let quiet = SequenceConfig { attempt_noise_max: 0.0, ..seq };
        let demos = SequenceConfig { context: Context::Demonstrations, ..quiet.clone() };
        let build = |s: SequenceConfig| {
            builder_with(s).build(4, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1)).unwrap()
        };
        assert_eq!(build(quiet), build(demos));
    }

    #[test]
    fn blank_goal_empties_the_images_it_names_and_nothing_else() {
        let build = |blank_goal| {
            let b = builder_with(SequenceConfig { episodes: 3, blank_goal, ..Default::default() });
            b.build(2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(4)).unwrap()
        };
        let (full, trial, all) =
            (build(None), build(Some(GoalBlanking::Trial)), build(Some(GoalBlanking::All)));
        let ink = |b: &Batch, seq: usize, ep: usize| {
            b.images[(seq * 3 + ep) * 1024..(seq * 3 + ep + 1) * 1024].iter().sum::<f32>()
        };
        for seq in 0..2 {
            for ep in 0..3 {
                assert!(ink(&full, seq, ep) > 1.0);
                assert_eq!(
                    ink(&trial, seq, ep) == 0.0,
                    ep == 2,
                    "trial blanks the last episode only"
                );
                assert_eq!(ink(&all, seq, ep), 0.0);
            }
        }
        assert_eq!(
            (&trial.steps, &trial.targets),
            (&full.steps, &full.targets),
            "the rest of the batch is unchanged"
        );
        assert_eq!(full.images[..2048], trial.images[..2048]);
        let cfg: SequenceConfig = serde_json::from_str(r#"{"blank_goal": "all"}"#).unwrap();
        assert_eq!(cfg.blank_goal, Some(GoalBlanking::All));
    }

    #[test]
    fn input_noise_moves_the_inputs_not_the_targets() {
        let clean = builder(Pairing::Same)
            .build(8, &mut rand_chacha::ChaCha8Rng::seed_from_u64(2))
            .unwrap();
        let noisy = builder_with(SequenceConfig { input_noise_max: 0.2, ..Default::default() });
        let b = noisy.build(8, &mut rand_chacha::ChaCha8Rng::seed_from_u64(2)).unwrap();
        // Executed actions (o_{t+1}[0..2]) sit further from the clean targets, and
        // the rewards the tokens hold say so.
        let spread = |b: &Batch| {
            let (mut d, mut r, mut n) = (0f64, 0f64, 0usize);
            for ep in 0..b.batch * b.episodes {
                for t in 0..b.horizon {
                    let o = &b.steps[(ep * (b.horizon + 1) + t + 1) * OBS_DIM..][..OBS_DIM];
                    let a = &b.targets[(ep * b.horizon + t) * ACTION_DIM..][..ACTION_DIM];
                    d += ((o[0] - a[0]).powi(2) + (o[1] - a[1]).powi(2)).sqrt() as f64;
                    r += o[5] as f64;
                    n += 1;
                    assert_eq!(o[2], a[2], "the lift is never noised");
                }
            }
            (d / n as f64, r / n as f64)
        };
        let ((dc, rc), (dn, rn)) = (spread(&clean), spread(&b));
        assert!(dc < 0.01 && dn > 0.04, "mean action error clean {dc}, noisy {dn}");
        assert!(
            (rn + dn).abs() < 1e-4 && rn < rc,
            "rewards follow the executed actions: {rn} vs {dn}"
        );
        // The targets are the clean expert actions either way: same tasks, same targets
        // up to the sampler, so every target is finite and the batch shapes agree.
        assert!(b.targets.iter().all(|v| v.is_finite()) && b.targets.len() == clean.targets.len());
        assert!(SequenceConfig { input_noise_max: f32::NAN, ..Default::default() }
            .validate()
            .is_err());
        assert!(SequenceConfig { input_noise_max: -0.1, ..Default::default() }.validate().is_err());
    }

    #[test]
    fn shapes_and_token_contents_follow_the_design() {
        let b = builder(Pairing::Same)
            .build(3, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0))
            .unwrap();
        assert_eq!(b.images.len(), 3 * 2 * 32 * 32);
        assert_eq!(b.steps.len(), 3 * 2 * 51 * OBS_DIM);
        assert_eq!(b.targets.len(), 3 * 2 * 50 * 3);
        assert_eq!(b.mask.len(), 3 * 2 * 50);
        let tok = |seq: usize, ep: usize, t: usize| {
            &b.steps[((seq * 2 + ep) * 51 + t) * OBS_DIM..][..OBS_DIM]
        };
        let tgt =
            |seq: usize, ep: usize, t: usize| &b.targets[((seq * 2 + ep) * 50 + t) * 3..][..3];
        assert!(tok(0, 0, 0).iter().all(|&v| v == 0.0), "o_1 is all zeros");
        // o_{t+1} holds the noisy a_t: close to the clean target, not equal.
        for t in 0..50 {
            let (o, a) = (tok(1, 0, t + 1), tgt(1, 0, t));
            assert!((o[0] - a[0]).abs() < 0.03 && (o[1] - a[1]).abs() < 0.03 && o[2] == a[2]);
            assert!(o[5] < 0.0 && o[5] > -0.05, "expert reward {}", o[5]);
            assert!((o[6] - (t + 1) as f32 / 50.0).abs() < 1e-6);
        }
        assert_eq!(tok(1, 0, 50)[6], 1.0, "END token time is 1");
        // Same pairing: equal targets in both episodes, different image noise.
        assert_eq!(tgt(2, 0, 7), tgt(2, 1, 7));
        assert_ne!(b.images[4 * 1024..5 * 1024], b.images[5 * 1024..6 * 1024]);
        // Each episode's true dynamics: shared by a sequence's episodes, a new draw per sequence.
        assert_eq!(b.dynamics.len(), 3 * 2 * DYNAMICS_DIM);
        let dynamics =
            |seq: usize, ep: usize| &b.dynamics[(seq * 2 + ep) * DYNAMICS_DIM..][..DYNAMICS_DIM];
        assert_eq!(dynamics(1, 0), dynamics(1, 1));
        assert_ne!(dynamics(0, 0), dynamics(1, 0));
        assert!(b.dynamics.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn cross_pairing_changes_the_drawing_and_same_seed_same_batch() {
        let bc = builder(Pairing::Cross);
        let a = bc.build(2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(5)).unwrap();
        let b = bc.build(2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(5)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.targets[..150], a.targets[150..300]);
    }
}
