//! What a training run records at each evaluation (`metrics.jsonl`, one JSON
//! object per line), read back by the curves plot and the sweep's summaries;
//! how a record is appended whole or not at all, and how a resumed run cuts
//! the records after its checkpoint.

use std::io::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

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

/// Appends one record to `metrics.jsonl` as a whole line or not at all: a
/// write that fails part way (a full disk) is cut back to the file's length
/// before it, so that a strict JSONL reader never meets half a record.
pub fn append_record(file: &mut std::fs::File, rec: &EvalRecord) -> std::io::Result<()> {
    let before = file.metadata()?.len();
    let line = format!("{}\n", serde_json::to_string(rec).expect("record serialises"));
    match file.write_all(line.as_bytes()).and_then(|_| file.flush()) {
        Ok(()) => Ok(()),
        Err(e) => {
            let _ = file.set_len(before);
            Err(e)
        }
    }
}

/// Drops the evaluation records of `metrics.jsonl` after `step` (a resumed run
/// re-evaluates what came after its checkpoint), rewriting the file atomically.
/// A line that is not a whole JSON record (one cut by a crash or a full disk
/// in an older run) is dropped too, and said so.
pub fn truncate_metrics(path: &Path, step: usize) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text =
        icrl_env::shared::io::read_text_bounded(path, icrl_env::shared::io::FileKind::Metrics)
            .map_err(|e| Error::File { path: path.display().to_string(), reason: e.to_string() })?;
    let mut cut = 0usize;
    let kept: String = text
        .lines()
        .filter(|l| match serde_json::from_str::<serde_json::Value>(l) {
            Ok(v) => !serde_json::from_value::<EvalRecord>(v).is_ok_and(|r| r.step > step),
            Err(_) => {
                cut += 1;
                false
            }
        })
        .map(|l| format!("{l}\n"))
        .collect();
    if cut > 0 {
        eprintln!("{}: dropped {cut} line(s) that are not whole JSON records", path.display());
    }
    icrl_env::shared::io::write_atomic(path, kept.as_bytes()).map_err(Error::from)
}
