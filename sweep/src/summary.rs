//! A point's summary: `<results_dir>/<sweep>/points/<id>.json`, a few
//! kilobytes, committed. It holds the point's overrides, its final
//! evaluation by the runtime, its training curve, wall time and the git
//! revision, and it is what makes a point finished: `run` skips a point whose
//! summary says `done`, so a sweep resumes wherever the repository goes.

use std::path::Path;

use icrl_env::{AugmentConfig, GoalBlanking, Interval, Pairing, Split, SuccessRate};
use icrl_trainer::train::EvalRecord;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::plan::{Plan, Point};

/// The `format` field of every summary.
pub const FORMAT: &str = "icrl-sweep-point";
/// The newest summary version this code reads and writes.
pub const VERSION: u32 = 1;

/// Whether the point finished.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Trained and evaluated: the point is finished.
    Done,
    /// Training or evaluation failed (`error` says why); `run` tries it again.
    Failed,
}

/// One reference policy's figures on the same tasks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// `expert`, `copy`, `mean` or `F-PS`.
    pub policy: String,
    /// Episode 1 (none for copy, which needs a demonstration).
    pub zero_shot: Option<Interval>,
    /// Episode 2.
    pub one_shot: Option<Interval>,
}

/// The final evaluation on one split and pairing, closed loop, by the runtime.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Training-pool tasks or held-out tasks.
    pub split: Split,
    /// The pairing.
    pub pairing: Pairing,
    /// Number of tasks.
    pub tasks: usize,
    /// Seed of the tasks.
    pub seed: u64,
    /// The model, episode 1 (no demonstration).
    pub zero_shot: Interval,
    /// The model, episode 2 after the expert's demonstration.
    pub one_shot: Interval,
    /// The model's one-shot distance per step, averaged over tasks.
    pub one_shot_by_step: Vec<f64>,
    /// The reference policies on the same tasks.
    pub references: Vec<Reference>,
    /// Mean distance between the model's one-shot actions and F-PS's (finite pools only).
    pub closeness_fps: Option<Interval>,
    /// Mean distance between the model's one-shot actions and copy's.
    pub closeness_copy: Option<Interval>,
    /// The model's one-shot success rates: the share of trials whose mean
    /// per-step distance is below each of [`icrl_env::SUCCESS_THRESHOLDS`].
    /// Empty in summaries written before it was recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub one_shot_success: Vec<SuccessRate>,
    /// The model's one-shot return (the sum of the trial's rewards).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub one_shot_return: Option<Interval>,
    /// The model's figures were measured with these goal images blanked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blank_goal: Option<GoalBlanking>,
    /// The held-out tasks were drawn with these augmentations instead of the
    /// model's trained ones (`eval.augment`; test split only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augment: Option<AugmentConfig>,
    /// With `eval.attempts`: the distance per attempt with no demonstration,
    /// the model's curve first, then the references' (on the first pairing's
    /// evaluation of each split only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub attempts: Vec<icrl_env::AttemptCurve>,
    /// With `eval.attempt_noise`: the same curves played exploring.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub attempts_explored: Vec<icrl_env::AttemptCurve>,
    /// With `eval.attempts_reward_ablation`: the model's curve with every
    /// reward replaced by the mean reward of its own curve.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attempts_rewards_replaced: Option<icrl_env::AttemptCurve>,
    /// With `eval.demo_noise`: the trial after suboptimal demonstrations,
    /// one entry per level.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub suboptimal_demos: Vec<icrl_runtime::policy_eval::SuboptimalDemo>,
    /// With `eval.order_free`: the order-free one-shot distance (the trial's
    /// ink in its best stroke order) of the model, then the references.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub order_free: Vec<(String, Interval)>,
}

impl Evaluation {
    /// The one-shot success rate below `threshold`, if it was recorded.
    pub fn success_below(&self, threshold: f64) -> Option<f64> {
        self.one_shot_success
            .iter()
            .find(|s| (s.threshold - threshold).abs() < 1e-12)
            .map(|s| s.rate)
    }

    /// A reference policy's one-shot mean, if it was evaluated.
    pub fn reference_one_shot(&self, policy: &str) -> Option<f64> {
        self.references.iter().find(|r| r.policy == policy).and_then(|r| r.one_shot).map(|i| i.mean)
    }
}

/// A point's summary file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointSummary {
    /// Always [`FORMAT`].
    pub format: String,
    /// The summary version ([`VERSION`]).
    pub version: u32,
    /// The sweep's name.
    pub sweep: String,
    /// The point's id.
    pub id: String,
    /// The point's number when it ran.
    pub index: usize,
    /// Finished or failed.
    pub status: Status,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The point's overrides on top of the base, as `key = value` TOML.
    pub overrides: Vec<String>,
    /// The point's coordinates `(axis, value)`.
    pub coords: Vec<(String, String)>,
    /// Optimiser steps trained.
    pub steps: usize,
    /// Seconds of training in the process that finished the point (its part
    /// only, when it resumed).
    pub train_s: f64,
    /// Seconds of the final evaluation.
    pub eval_s: f64,
    /// The step a resumed run started from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resumed_from: Option<usize>,
    /// Threads the training used.
    pub threads: usize,
    /// `git describe --always --dirty` of the root, or `unknown`.
    pub git_rev: String,
    /// Seconds since the Unix epoch when the summary was written.
    pub written_at: u64,
    /// The final evaluation, per split and pairing.
    pub evals: Vec<Evaluation>,
    /// The training run's evaluation records (`metrics.jsonl`).
    pub curve: Vec<EvalRecord>,
}

impl PointSummary {
    /// The evaluation on `split` with `pairing`.
    pub fn eval(&self, split: Split, pairing: Pairing) -> Option<&Evaluation> {
        self.evals.iter().find(|e| e.split == split && e.pairing == pairing)
    }

    /// The summary's text as written to disk.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a summary serialises") + "\n"
    }
}

/// The override list of a point as written in summaries.
pub fn override_lines(p: &Point) -> Vec<String> {
    p.overrides.iter().map(|(k, v)| format!("{k} = {v}")).collect()
}

/// Reads a point's summary, if there is one, and checks that it belongs to
/// this sweep and point: a truncated file, another format or sweep, or other
/// overrides are errors (nothing is overwritten).
pub fn read(plan: &Plan, p: &Point) -> Result<Option<PointSummary>> {
    let path = plan.summary_path(p);
    // Not `exists()`, which follows links: a link that loops or points
    // nowhere is a summary that cannot be read, not a missing one.
    match std::fs::symlink_metadata(&path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        _ => read_file(&path, plan, p).map(Some),
    }
}

fn read_file(path: &Path, plan: &Plan, p: &Point) -> Result<PointSummary> {
    let bad = |reason: String| Error::BadSummary { path: path.display().to_string(), reason };
    let text = icrl_env::shared::io::read_text_bounded(path, icrl_env::shared::io::FileKind::Json)
        .map_err(|e| bad(format!("cannot be read as a file ({e})")))?;
    let head: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        bad(if e.is_eof() {
            format!("not a complete JSON file ({e})")
        } else if ["NaN", "Infinity"].iter().any(|w| text.contains(w)) {
            format!("holds NaN or an infinity, which JSON has no number for ({e})")
        } else {
            format!("not valid JSON ({e})")
        })
    })?;
    if head.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
        return Err(bad(format!("not an icrl-sweep point summary (format is not {FORMAT:?})")));
    }
    let version = head.get("version").and_then(|v| v.as_u64()).unwrap_or(0);
    if version == 0 || version > VERSION as u64 {
        return Err(bad(format!(
            "summary version {version} is not one this icrl-sweep reads (1..={VERSION})"
        )));
    }
    let s: PointSummary =
        serde_json::from_value(head).map_err(|e| bad(format!("malformed summary: {e}")))?;
    if s.sweep != plan.sweep.name {
        return Err(bad(format!("it belongs to sweep {:?}, not {:?}", s.sweep, plan.sweep.name)));
    }
    if s.id != p.id {
        return Err(bad(format!("it is the summary of point {:?}, not {:?}", s.id, p.id)));
    }
    check_figures(&s).map_err(bad)?;
    let ours = override_lines(p);
    if s.overrides != ours {
        return Err(bad(format!(
            "it was made with the overrides {:?}, but the sweep file now gives {:?}",
            s.overrides, ours
        )));
    }
    Ok(s)
}

/// The figures a report would draw from: every evaluation over at least
/// one task, its distances finite and not negative.
fn check_figures(s: &PointSummary) -> std::result::Result<(), String> {
    for e in &s.evals {
        if e.tasks == 0 {
            return Err(format!("its {:?} evaluation has tasks: 0", e.split));
        }
        for (what, i) in [("zero_shot", &e.zero_shot), ("one_shot", &e.one_shot)] {
            let fine = |v: f64| v.is_finite() && v >= 0.0;
            if !(fine(i.mean) && fine(i.half_width)) {
                return Err(format!(
                    "its {:?} evaluation's {what} is {} ± {}: a distance is finite and not negative",
                    e.split, i.mean, i.half_width
                ));
            }
        }
    }
    Ok(())
}

/// Writes a summary atomically (temp file, then rename).
pub fn write(plan: &Plan, p: &Point, s: &PointSummary) -> Result<()> {
    let path = plan.summary_path(p);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    icrl_env::shared::io::write_atomic(&path, s.to_json().as_bytes())?;
    Ok(())
}

/// `git describe --always --dirty` in `root`, or `unknown` outside a repository.
pub fn git_revision(root: &Path) -> String {
    std::process::Command::new("git")
        .args(["describe", "--always", "--dirty", "--abbrev=12"])
        .current_dir(root)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// Seconds since the Unix epoch.
pub fn now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}
