//! What a training run records at each evaluation (`metrics.jsonl`, one JSON
//! object per line), read back by the curves plot and the sweep's summaries.

use serde::{Deserialize, Serialize};

/// One evaluation's figures (closed loop unless named teacher-forced).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// The optimiser step.
    pub step: usize,
    /// Training tasks, episode 1 (zero-shot), closed loop.
    pub train_zero_shot: f64,
    /// Training tasks, episode 2 after a demonstration, closed loop.
    pub train_one_shot: f64,
    /// Held-out tasks, zero-shot, closed loop.
    pub test_zero_shot: f64,
    /// Held-out tasks, one-shot, closed loop.
    pub test_one_shot: f64,
    /// 95% half-width of `test_one_shot`.
    pub test_one_shot_ci: f64,
    /// Teacher-forced MSE on held-out sequences (not a result; a learning signal).
    pub test_loss_teacher_forced: f64,
    /// Mean training loss since the previous evaluation.
    pub train_loss: f64,
    /// Teacher-forced loss per episode position (1, 2, ...) on held-out
    /// sequences: the paper's test-loss curves. Empty in records written
    /// before it was recorded, and for MAML.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub test_loss_by_episode: Vec<f64>,
    /// The same on sequences of training tasks (a fixed batch).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub train_loss_by_episode: Vec<f64>,
    /// Seconds of training since the run started, summed over resumes.
    pub elapsed_s: f64,
}
