//! Running one point in this process: take its lock, train it (resuming from
//! its last checkpoint when an earlier run was interrupted), evaluate its
//! final ONNX file with the runtime, and write its summary. This is what
//! `icrl-sweep run --index I` does for a scheduler, and what each child of a
//! local `run` does.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::time::Instant;

use icrl_env::Split;
use icrl_runtime::policy_eval::closeness;
use icrl_runtime::{evaluate_policy, EvalMeasures, EvalSpec, IcrlPolicy};
use icrl_trainer::train::{latest_checkpoint, train, StepCallback, TrainOptions};

use crate::error::{Error, Result};
use crate::lock::PointLock;
use crate::plan::{Plan, Point};
use crate::summary::{self, Evaluation, PointSummary, Reference, Status};

/// The prefix of the machine-readable lines a child writes to stderr
/// (`@icrl-sweep progress DONE TOTAL`, `@icrl-sweep phase NAME`).
pub const LINE_PREFIX: &str = "@icrl-sweep";

/// How a point shows its progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// The trainer's own progress: a bar on a terminal, a plain line every
    /// 30 s in a log (a scheduler's array task).
    Bar,
    /// Machine-readable lines on stderr for a parent process to draw.
    Lines,
    /// Nothing.
    Hidden,
}

/// How to run a point.
#[derive(Debug, Clone, Copy)]
pub struct PointOptions {
    /// Threads for training (0: all cores).
    pub threads: usize,
    /// Progress display.
    pub progress: Progress,
}

/// What running a point did.
#[derive(Debug)]
pub enum Outcome {
    /// The point was trained and evaluated now; its summary is written.
    Finished(Box<PointSummary>),
    /// Its summary already said it was done: nothing ran.
    AlreadyDone,
}

/// The lock file of a point: beside its run folder.
pub fn lock_path(plan: &Plan, p: &Point) -> PathBuf {
    let run = plan.run_dir(p);
    run.parent().expect("a run folder has a parent").join(format!("{}.lock", p.id))
}

/// Runs point `index` of `plan` unless it is finished. A failure is recorded
/// as a failed summary (never over a finished one) and returned as an error.
pub fn run_point(plan: &Plan, index: usize, opts: &PointOptions) -> Result<Outcome> {
    let p = plan.point(index)?;
    if summary::read(plan, p)?.is_some_and(|s| s.status == Status::Done) {
        return Ok(Outcome::AlreadyDone);
    }
    let _lock = PointLock::acquire(&lock_path(plan, p), &p.id)?;
    // Another process may have finished it while we waited for nothing.
    if summary::read(plan, p)?.is_some_and(|s| s.status == Status::Done) {
        return Ok(Outcome::AlreadyDone);
    }
    let result = std::panic::catch_unwind(AssertUnwindSafe(|| train_and_evaluate(plan, p, opts)))
        .unwrap_or_else(|panic| {
            Err(Error::Point {
                id: p.id.clone(),
                reason: format!("panicked: {}", panic_message(&panic)),
            })
        });
    match result {
        Ok(s) => {
            summary::write(plan, p, &s)?;
            Ok(Outcome::Finished(Box::new(s)))
        }
        Err(e) => {
            let failed = failed_summary(plan, p, opts.threads, &e.to_string());
            summary::write(plan, p, &failed)?;
            Err(Error::Point { id: p.id.clone(), reason: e.to_string() })
        }
    }
}

/// A summary of `p` with its identity filled in and no figures yet.
fn blank_summary(plan: &Plan, p: &Point, status: Status, threads: usize) -> PointSummary {
    PointSummary {
        format: summary::FORMAT.into(),
        version: summary::VERSION,
        sweep: plan.sweep.name.clone(),
        id: p.id.clone(),
        index: p.index,
        status,
        error: None,
        overrides: summary::override_lines(p),
        coords: p.coords.clone(),
        steps: 0,
        train_s: 0.0,
        eval_s: 0.0,
        resumed_from: None,
        threads,
        git_rev: summary::git_revision(&plan.root),
        written_at: summary::now(),
        evals: Vec::new(),
        curve: Vec::new(),
    }
}

/// The summary of a point that failed: its error, and the curve so far.
pub fn failed_summary(plan: &Plan, p: &Point, threads: usize, error: &str) -> PointSummary {
    let run = plan.run_dir(p);
    PointSummary {
        error: Some(error.to_string()),
        steps: latest_checkpoint(&run).ok().flatten().map_or(0, |l| l.step),
        curve: icrl_trainer::plot::read_records(&run.join("metrics.jsonl")).unwrap_or_default(),
        ..blank_summary(plan, p, Status::Failed, threads)
    }
}

fn panic_message(panic: &Box<dyn std::any::Any + Send>) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".into())
}

/// Prints a machine-readable line for the parent process.
fn line(text: &str) {
    eprintln!("{LINE_PREFIX} {text}");
}

/// A step callback that writes progress lines at most four times a second.
fn progress_lines() -> StepCallback {
    let last = std::sync::Mutex::new(Instant::now() - std::time::Duration::from_secs(1));
    std::sync::Arc::new(move |done, total| {
        let mut last = last.lock().expect("progress lock is never poisoned");
        if done == total || last.elapsed().as_millis() >= 250 {
            *last = Instant::now();
            line(&format!("progress {done} {total}"));
        }
    })
}

fn train_and_evaluate(plan: &Plan, p: &Point, opts: &PointOptions) -> Result<PointSummary> {
    let mut cfg = p.config.clone();
    cfg.threads = opts.threads;
    let run = plan.run_dir(p);
    let latest = latest_checkpoint(&run)?;
    let resumed_from = latest.as_ref().map(|l| l.step);
    let t0 = Instant::now();
    let onnx = match latest {
        Some(l) if l.step >= cfg.steps => l.dir.join("model.onnx"),
        _ => {
            let on_step = (opts.progress == Progress::Lines).then(progress_lines);
            // A point's folder is its own run: always resumed, so that a
            // point stopped before its first checkpoint starts again there.
            let topts = TrainOptions {
                resume: true,
                progress: opts.progress == Progress::Bar,
                on_step,
                ..Default::default()
            };
            train(&cfg, &run, &topts)?.onnx
        }
    };
    let curve = icrl_trainer::plot::read_records(&run.join("metrics.jsonl"))?;
    // The run's own clock spans every resume; this process's alone may have trained nothing.
    let train_s = curve.last().map_or(0.0, |r| r.elapsed_s).max(t0.elapsed().as_secs_f64());
    if opts.progress == Progress::Lines {
        line("phase evaluate");
    }
    let t1 = Instant::now();
    let evals = evaluate(plan, &onnx)?;
    Ok(PointSummary {
        steps: cfg.steps,
        train_s,
        eval_s: t1.elapsed().as_secs_f64(),
        resumed_from,
        evals,
        curve,
        ..blank_summary(plan, p, Status::Done, opts.threads)
    })
}

/// The sweep's final evaluation of one ONNX file, by the runtime.
pub fn evaluate(plan: &Plan, onnx: &Path) -> Result<Vec<Evaluation>> {
    let policy = IcrlPolicy::load(onnx)?;
    let e = &plan.sweep.eval;
    let mut out = Vec::new();
    for &split in &e.splits {
        for &pairing in &e.pairings {
            // The attempts curve and the suboptimal demonstrations do not
            // depend on the pairing: measured on the first one only.
            let first = pairing == e.pairings[0];
            let measures = EvalMeasures {
                attempts: if first { e.measures.attempts } else { 0 },
                demo_noise: if first { e.measures.demo_noise.clone() } else { Vec::new() },
                ..e.measures.clone()
            };
            let spec = EvalSpec {
                pairing: Some(pairing),
                augment: e.augment.clone(),
                measures,
                ..EvalSpec::new(split, e.tasks, e.seed)
            };
            let report = evaluate_policy(&policy, &spec, true)?;
            // With blanking, the blanked row (second) is the model's figure.
            let (model, refs) = match e.measures.blank_goal {
                None => (&report.rows[0], &report.rows[1..]),
                Some(_) => (&report.rows[1], &report.rows[2..]),
            };
            let missing = || Error::Point {
                id: onnx.display().to_string(),
                reason: "the evaluation produced no figure".into(),
            };
            let near = if e.closeness { closeness(&policy, &spec)? } else { Vec::new() };
            let find = |name: &str| near.iter().find(|(n, _)| n == name).map(|(_, i)| *i);
            out.push(Evaluation {
                split,
                pairing,
                tasks: e.tasks,
                seed: e.seed,
                zero_shot: model.zero_shot.ok_or_else(missing)?,
                one_shot: model.one_shot.ok_or_else(missing)?,
                one_shot_by_step: model.one_shot_by_step.clone(),
                references: refs
                    .iter()
                    .map(|r| Reference {
                        policy: r.policy.clone(),
                        zero_shot: r.zero_shot,
                        one_shot: r.one_shot,
                    })
                    .collect(),
                closeness_fps: find("F-PS"),
                closeness_copy: find("copy"),
                one_shot_success: model.one_shot_success.clone(),
                one_shot_return: model.one_shot_return,
                blank_goal: e.measures.blank_goal,
                augment: if split == Split::Test { e.augment.clone() } else { None },
                attempts: report.attempts.clone(),
                attempts_explored: report.attempts_explored.clone(),
                attempts_rewards_replaced: report.attempts_rewards_replaced.clone(),
                suboptimal_demos: report.suboptimal_demos.clone(),
                order_free: report.order_free.clone(),
            });
        }
    }
    Ok(out)
}
