//! The progress of the training stages: a bar with rate and ETA on a
//! terminal; elsewhere (a Slurm log, a pipe, a CI job) plain lines, since a
//! bar is not drawn there and a run would otherwise say nothing until its
//! first evaluation.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// How often a log that is not a terminal gets a progress line.
const LINE_EVERY: Duration = Duration::from_secs(30);

/// Progress over a stage's optimiser steps.
pub(crate) struct StepProgress {
    bar: indicatif::ProgressBar,
    lines: Option<Lines>,
}

/// The plain-line form: the first step, then every [`LINE_EVERY`], then the last.
struct Lines {
    label: String,
    total: u64,
    first: u64,
    pos: u64,
    started: Instant,
    last_line: Option<Instant>,
    msg: String,
}

impl Lines {
    fn line(&mut self) {
        let secs = self.started.elapsed().as_secs_f64();
        let done = self.pos.saturating_sub(self.first);
        let rate = if secs > 0.0 { done as f64 / secs } else { 0.0 };
        let left = if rate > 0.0 {
            let s = (self.total.saturating_sub(self.pos)) as f64 / rate;
            format!("{} left", indicatif::HumanDuration(Duration::from_secs_f64(s)))
        } else {
            "time left unknown".into()
        };
        eprintln!(
            "{}step {}/{}  {}  {rate:.2} steps/s  {left}",
            self.label, self.pos, self.total, self.msg
        );
        self.last_line = Some(Instant::now());
    }
}

impl StepProgress {
    /// Progress over `steps` steps, `label` first; nothing without `progress`.
    pub(crate) fn new(progress: bool, steps: usize, label: &str) -> StepProgress {
        let terminal = std::io::stderr().is_terminal();
        let bar = if progress && terminal {
            indicatif::ProgressBar::new(steps as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        let template = format!("{label}{{bar:30}} {{pos}}/{{len}} steps  {{msg}}  [{{elapsed_precise}} < {{eta_precise}}, {{per_sec}}]");
        bar.set_style(indicatif::ProgressStyle::with_template(&template).expect("valid template"));
        let lines = (progress && !terminal).then(|| Lines {
            label: label.to_string(),
            total: steps as u64,
            first: 0,
            pos: 0,
            started: Instant::now(),
            last_line: None,
            msg: String::new(),
        });
        StepProgress { bar, lines }
    }

    /// The run resumes at step `pos`.
    pub(crate) fn set_position(&mut self, pos: u64) {
        self.bar.set_position(pos);
        if let Some(l) = &mut self.lines {
            (l.first, l.pos) = (pos, pos);
        }
    }

    /// One step done; `msg` is its latest loss.
    pub(crate) fn step(&mut self, msg: String) {
        self.bar.set_message(msg.clone());
        self.bar.inc(1);
        if let Some(l) = &mut self.lines {
            l.pos += 1;
            l.msg = msg;
            let due = l.last_line.is_none_or(|t| t.elapsed() >= LINE_EVERY);
            if due || l.pos == l.total {
                l.line();
            }
        }
    }

    /// A line above the bar (or in the log).
    pub(crate) fn println(&self, text: String) {
        if self.lines.is_some() || self.bar.is_hidden() {
            eprintln!("{text}");
        } else {
            self.bar.println(text);
        }
    }

    /// The stage is over: the bar goes.
    pub(crate) fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
