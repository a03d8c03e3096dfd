//! The episode API, Gymnasium style: `reset(seed) -> (EpisodeStart, Info)` and
//! `step(&Action) -> Step { obs, reward, terminated, truncated, info }`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::world::drawing::DEFAULT_HORIZON;
use crate::world::geometry::Point;
use crate::world::render::{
    add_noise, render_segments, GoalImage, DEFAULT_IMAGE_SIZE, DEFAULT_PEN_WIDTH, MAX_IMAGE_SIZE,
};
use crate::world::task::{Action, AugmentConfig, Task};

/// Floats per step token: `[a_x, a_y, a_lift, p_x, p_y, r, time]`.
pub const OBS_DIM: usize = 7;
/// Floats per action: `[x, y, lift]`.
pub const ACTION_DIM: usize = 3;
/// The names of the step-token features, in order (recorded in model metadata).
pub const OBS_LAYOUT: [&str; OBS_DIM] = [
    "prev_action_x",
    "prev_action_y",
    "prev_action_lift",
    "prev_pen_x",
    "prev_pen_y",
    "prev_reward",
    "time",
];

/// Environment settings shared by every task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Steps per episode `H` (= points per resampled drawing). Default 50.
    pub horizon: usize,
    /// Goal-image side S, 1..=105. Default 32.
    pub image_size: usize,
    /// Pen width of the goal image in canvas units. Default 0.025.
    pub pen_width: f32,
    /// Augmentations (the paper's Table 1 by default).
    pub augment: AugmentConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            horizon: DEFAULT_HORIZON,
            image_size: DEFAULT_IMAGE_SIZE,
            pen_width: DEFAULT_PEN_WIDTH,
            augment: AugmentConfig::default(),
        }
    }
}

impl EnvConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 || self.horizon > 1000 {
            return Err(Error::Config(format!(
                "horizon must be in 1..=1000, got {}",
                self.horizon
            )));
        }
        if self.image_size == 0 || self.image_size > MAX_IMAGE_SIZE {
            return Err(Error::Config(format!(
                "image_size must be in 1..={MAX_IMAGE_SIZE}, got {}",
                self.image_size
            )));
        }
        if !(self.pen_width.is_finite() && self.pen_width > 0.0 && self.pen_width < 0.5) {
            return Err(Error::Config(format!(
                "pen_width must be in (0, 0.5), got {}",
                self.pen_width
            )));
        }
        self.augment.validate()
    }
}

/// What a step token holds: the previous action, the pen position it produced,
/// its reward, and `(t - 1) / H`. All zeros at `t = 1`. The END token holds
/// `(a_H, p_H, r_H, 1)`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Observation {
    /// `a_{t-1}`.
    pub prev_action: Action,
    /// `p_{t-1}`, canvas coordinates.
    pub prev_pen: Point,
    /// `r_{t-1}`.
    pub prev_reward: f32,
    /// `(t - 1) / H`.
    pub time: f32,
}

impl Observation {
    /// The token features in [`OBS_LAYOUT`] order.
    pub fn to_features(&self) -> [f32; OBS_DIM] {
        let a = self.prev_action;
        [a.x, a.y, a.lift, self.prev_pen[0], self.prev_pen[1], self.prev_reward, self.time]
    }

    /// From token features in [`OBS_LAYOUT`] order.
    pub fn from_features(f: [f32; OBS_DIM]) -> Self {
        Observation {
            prev_action: Action::from_array([f[0], f[1], f[2]]),
            prev_pen: [f[3], f[4]],
            prev_reward: f[5],
            time: f[6],
        }
    }
}

/// What the agent sees when an episode starts: the goal image (the task
/// description, the episode's first token) and the first observation.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeStart {
    /// The goal image, with image noise.
    pub goal: GoalImage,
    /// `o_1`, all zeros.
    pub obs: Observation,
}

/// Diagnostics that the agent does not see.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Info {
    /// Steps taken so far in this episode.
    pub t: usize,
    /// The pen position after the step, canvas coordinates.
    pub pen: Point,
    /// The expert's action for the step just taken (for the reward).
    pub expert_action: Action,
}

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The next observation (after the last step: the END token).
    pub obs: Observation,
    /// `r_t = -|| (x, y) - a*_t.xy ||`.
    pub reward: f32,
    /// True after step `H`.
    pub terminated: bool,
    /// Never true: episodes have a fixed horizon.
    pub truncated: bool,
    /// Diagnostics.
    pub info: Info,
}

/// One task's environment. Owns its RNG (seeded by `reset`), which draws the
/// goal-image noise.
#[derive(Debug, Clone)]
pub struct StrokeEnv {
    cfg: EnvConfig,
    task: Task,
    expert: Vec<Action>,
    clean_goal: GoalImage,
    rng: ChaCha8Rng,
    t: usize,
    started: bool,
    pen: Point,
    ink: Vec<(Point, Point)>,
}

impl StrokeEnv {
    /// An environment for `task`. The task's horizon must match the config's.
    pub fn new(task: Task, cfg: EnvConfig) -> Result<StrokeEnv> {
        cfg.validate()?;
        if task.horizon() != cfg.horizon {
            return Err(Error::ShapeMismatch {
                what: "task horizon".into(),
                expected: cfg.horizon,
                got: task.horizon(),
            });
        }
        let clean_goal = clean_goal_image(&task, &cfg);
        let expert = task.expert_actions();
        Ok(StrokeEnv {
            cfg,
            task,
            expert,
            clean_goal,
            rng: ChaCha8Rng::seed_from_u64(0),
            t: 0,
            started: false,
            pen: [0.0; 2],
            ink: Vec::new(),
        })
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The expert's actions `a*_1..a*_H`.
    pub fn expert_actions(&self) -> &[Action] {
        &self.expert
    }

    /// The goal image without noise.
    pub fn clean_goal(&self) -> &GoalImage {
        &self.clean_goal
    }

    /// The segments inked so far in this episode (canvas coordinates).
    pub fn ink(&self) -> &[(Point, Point)] {
        &self.ink
    }

    /// Starts an episode: reseeds the RNG, draws the goal image's noise.
    pub fn reset(&mut self, seed: u64) -> (EpisodeStart, Info) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.t = 0;
        self.started = true;
        self.pen = [0.0; 2];
        self.ink.clear();
        let mut goal = self.clean_goal.clone();
        add_noise(&mut goal, self.cfg.augment.image_noise, &mut self.rng);
        (
            EpisodeStart { goal, obs: Observation::default() },
            Info { t: 0, pen: self.pen, expert_action: self.expert[0] },
        )
    }

    /// Executes an action: the pen moves to `A_T(x, y)`, inking a segment from the
    /// previous position unless the pen lifts (no segment at the first step).
    pub fn step(&mut self, action: &Action) -> Result<Step> {
        if !self.started || self.t >= self.cfg.horizon {
            return Err(Error::EpisodeOver);
        }
        if !action.is_finite() {
            return Err(Error::InvalidAction { action: action.to_array() });
        }
        let expert = self.expert[self.t];
        let pen = self.task.pen_for(action);
        // A finite action so far out (1e30) that its pen or its distance
        // overflows would put infinities in the tokens: refused alike, before
        // the episode moves.
        let reward = -action.xy_distance(&expert);
        if !(reward.is_finite() && pen.iter().all(|v| v.is_finite())) {
            return Err(Error::InvalidAction { action: action.to_array() });
        }
        if self.t > 0 && !action.is_lift() {
            self.ink.push((self.pen, pen));
        }
        self.pen = pen;
        self.t += 1;
        let obs = Observation {
            prev_action: *action,
            prev_pen: pen,
            prev_reward: reward,
            time: self.t as f32 / self.cfg.horizon as f32,
        };
        let terminated = self.t == self.cfg.horizon;
        Ok(Step {
            obs,
            reward,
            terminated,
            truncated: false,
            info: Info { t: self.t, pen, expert_action: expert },
        })
    }
}

/// The noise-free goal image of a task: its resampled drawing's pen-down segments.
pub fn clean_goal_image(task: &Task, cfg: &EnvConfig) -> GoalImage {
    render_segments(task.target.segments(), cfg.image_size, cfg.pen_width)
}
