//! Running a sweep on this machine: every unfinished point, `jobs` at a time,
//! each in a child process (`icrl-sweep run --index I`) with its share of the
//! cores, so that points never share a thread pool and one point's crash
//! cannot take the others down. A progress bar per running point and one
//! for the sweep, with rates and ETAs; plain lines when stderr is not a
//! terminal. A failed point is recorded and the others go on.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::error::{Error, Result};
use crate::plan::{Plan, Point};
use crate::point::{failed_summary, LINE_PREFIX};
use crate::summary::{self, Status};

/// Exit code of `run --index` when another process holds the point's lock.
pub const EXIT_BUSY: i32 = 3;

/// How to run a sweep locally.
#[derive(Debug, Clone)]
pub struct LocalOptions {
    /// Points run at once.
    pub jobs: usize,
    /// Training threads per point; default: the cores split between the jobs.
    pub threads: Option<usize>,
    /// The `icrl-sweep` binary the children run.
    pub exe: PathBuf,
}

/// What a local run did, point by point.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct RunReport {
    /// Points trained and evaluated now.
    pub ran: Vec<String>,
    /// Points whose summaries already said done.
    pub skipped: Vec<String>,
    /// Points held by another process.
    pub busy: Vec<String>,
    /// Points that failed, with their error.
    pub failed: Vec<(String, String)>,
}

struct Running {
    point: usize,
    child: Child,
    reader: std::thread::JoinHandle<()>,
    tail: Arc<Mutex<VecDeque<String>>>,
    bar: ProgressBar,
    started: Instant,
}

/// Lines of a child's stderr kept for the failure message.
const TAIL_LINES: usize = 12;

/// How often the running points' progress is printed when stderr is not a terminal.
const STATUS_EVERY: Duration = Duration::from_secs(30);

/// An ETA as text; "unknown" when it is beyond any real run (the rate
/// estimate after the sweep was paused, or before any progress).
fn eta_text(eta: Duration) -> String {
    if eta > Duration::from_secs(30 * 24 * 3600) {
        "unknown (no recent progress)".into()
    } else {
        indicatif::HumanDuration(eta).to_string()
    }
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Runs every unfinished point of `plan`.
pub fn run_all(plan: &Plan, opts: &LocalOptions) -> Result<RunReport> {
    if opts.jobs == 0 {
        return Err(Error::Sweep {
            file: plan.file.display().to_string(),
            reason: "--jobs must be at least 1".into(),
        });
    }
    let threads = opts.threads.unwrap_or_else(|| (cores() / opts.jobs).max(1));
    // Every summary is checked before anything runs: a bad one stops the run.
    let mut report = RunReport::default();
    let mut queue: VecDeque<usize> = VecDeque::new();
    for p in &plan.points {
        match summary::read(plan, p)? {
            Some(s) if s.status == Status::Done => report.skipped.push(p.id.clone()),
            _ => queue.push_back(p.index),
        }
    }
    let terminal = std::io::stderr().is_terminal();
    let multi = MultiProgress::with_draw_target(if terminal {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let say = |m: &MultiProgress, text: String| {
        if terminal {
            let _ = m.println(text);
        } else {
            eprintln!("{text}");
        }
    };
    say(
        &multi,
        format!(
            "{}: {} points, {} finished, {} to run, {} at a time with {threads} threads each",
            plan.sweep.name,
            plan.points.len(),
            report.skipped.len(),
            queue.len(),
            opts.jobs
        ),
    );
    // The sweep's bar counts steps, so that its ETA moves before a point ends.
    let total_steps: u64 = queue.iter().map(|&i| plan.points[i].config.steps as u64).sum();
    let overall = multi.add(ProgressBar::new(total_steps));
    overall.set_style(
        ProgressStyle::with_template("sweep {bar:30} {msg} [{elapsed_precise} < {eta_precise}]")
            .expect("valid template"),
    );
    let to_run = queue.len();
    let (mut ended, mut ended_steps) = (0usize, 0u64);
    let mut last_status = Instant::now();
    let point_style = ProgressStyle::with_template(
        "{prefix:>32} {bar:25} {pos}/{len} steps {msg} [{per_sec}, {eta}]",
    )
    .expect("valid template");

    let mut running: Vec<Running> = Vec::new();
    while !queue.is_empty() || !running.is_empty() {
        while running.len() < opts.jobs {
            let Some(index) = queue.pop_front() else { break };
            let p = &plan.points[index];
            let bar = multi.insert_before(&overall, ProgressBar::new(p.config.steps as u64));
            bar.set_style(point_style.clone());
            bar.set_prefix(p.id.clone());
            say(&multi, format!("start {index} {}", p.id));
            running.push(spawn(plan, p, threads, &opts.exe, bar)?);
        }
        std::thread::sleep(Duration::from_millis(100));
        overall.set_position(ended_steps + running.iter().map(|r| r.bar.position()).sum::<u64>());
        overall.set_message(format!("{ended}/{to_run} points"));
        if !terminal && last_status.elapsed() >= STATUS_EVERY {
            last_status = Instant::now();
            for r in &running {
                eprintln!(
                    "  {}: {}/{} steps, {:.1} steps/s",
                    plan.points[r.point].id,
                    r.bar.position(),
                    r.bar.length().unwrap_or(0),
                    r.bar.per_sec()
                );
            }
            eprintln!(
                "  sweep: {ended}/{to_run} points, {}/{total_steps} steps, ETA {}",
                overall.position(),
                eta_text(overall.eta())
            );
        }
        let mut i = 0;
        while i < running.len() {
            let status = running[i]
                .child
                .try_wait()
                .map_err(|e| Error::Scheduler(format!("waiting for a point: {e}")))?;
            let Some(status) = status else {
                i += 1;
                continue;
            };
            let r = running.swap_remove(i);
            let _ = r.reader.join();
            r.bar.finish_and_clear();
            multi.remove(&r.bar);
            let p = &plan.points[r.point];
            ended += 1;
            ended_steps += p.config.steps as u64;
            let secs = r.started.elapsed().as_secs_f64();
            let tail: Vec<String> = r.tail.lock().expect("tail lock").iter().cloned().collect();
            match status.code() {
                Some(0) => {
                    let line = match summary::read(plan, p) {
                        Ok(Some(s)) if s.status == Status::Done => {
                            let fig = s.evals.first().map_or(String::new(), |e| {
                                format!(": {} one-shot {}", e.split, e.one_shot)
                            });
                            format!("done {} {}{fig} ({secs:.0} s)", p.index, p.id)
                        }
                        _ => format!("done {} {} ({secs:.0} s)", p.index, p.id),
                    };
                    say(&multi, line);
                    report.ran.push(p.id.clone());
                }
                Some(EXIT_BUSY) => {
                    say(&multi, format!("busy {} {}: another process runs it", p.index, p.id));
                    report.busy.push(p.id.clone());
                }
                code => {
                    let error = record_failure(plan, p, threads, code, &tail);
                    say(&multi, format!("FAILED {} {}: {error}", p.index, p.id));
                    report.failed.push((p.id.clone(), error));
                }
            }
        }
    }
    overall.finish_and_clear();
    // In plan order, whichever finished first.
    let index = |id: &String| plan.points.iter().position(|p| &p.id == id);
    report.ran.sort_by_key(index);
    report.busy.sort_by_key(index);
    report.failed.sort_by_key(|(id, _)| index(id));
    Ok(report)
}

/// The failure's message; a failed summary is written unless the child wrote one.
fn record_failure(
    plan: &Plan,
    p: &Point,
    threads: usize,
    code: Option<i32>,
    tail: &[String],
) -> String {
    let last = tail
        .iter()
        .rev()
        .find(|l| l.starts_with("error"))
        .or(tail.last())
        .cloned()
        .unwrap_or_default();
    match summary::read(plan, p) {
        Ok(Some(s)) if s.status == Status::Failed => s.error.unwrap_or(last),
        Ok(Some(_)) => last,
        _ => {
            let how =
                code.map_or("was killed by a signal".to_string(), |c| format!("exited with {c}"));
            let error = format!("the point's process {how}; last output: {}", tail.join(" | "));
            let s = failed_summary(plan, p, threads, &error);
            if let Err(e) = summary::write(plan, p, &s) {
                eprintln!("warning: could not record the failure of {}: {e}", p.id);
            }
            error
        }
    }
}

fn spawn(plan: &Plan, p: &Point, threads: usize, exe: &Path, bar: ProgressBar) -> Result<Running> {
    let log_path = plan.run_dir(p).with_file_name(format!("{}.log", p.id));
    if let Some(dir) = log_path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| Error::io(&log_path, e))?;
    let mut child = Command::new(exe)
        .arg("run")
        .arg(&plan.file)
        .arg("--root")
        .arg(&plan.root)
        .args([
            "--index",
            &p.index.to_string(),
            "--threads",
            &threads.to_string(),
            "--progress-lines",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| Error::Scheduler(format!("cannot start {}: {e}", exe.display())))?;
    let stderr = child.stderr.take().expect("stderr is piped");
    let tail = Arc::new(Mutex::new(VecDeque::new()));
    let (t, b) = (tail.clone(), bar.clone());
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if let Some(rest) = line.strip_prefix(LINE_PREFIX) {
                let words: Vec<&str> = rest.split_whitespace().collect();
                match words.as_slice() {
                    ["progress", done, total] => {
                        if let (Ok(d), Ok(n)) = (done.parse::<u64>(), total.parse::<u64>()) {
                            b.set_length(n);
                            b.set_position(d);
                        }
                    }
                    ["phase", name] => b.set_message(name.to_string()),
                    _ => {}
                }
                continue;
            }
            let _ = writeln!(log, "{line}");
            let mut t = t.lock().expect("tail lock");
            t.push_back(line);
            if t.len() > TAIL_LINES {
                t.pop_front();
            }
        }
    });
    Ok(Running { point: p.index, child, reader, tail, bar, started: Instant::now() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_eta_beyond_any_run_reads_unknown() {
        assert_eq!(eta_text(Duration::from_secs(u64::MAX / 4)), "unknown (no recent progress)");
        let soon = eta_text(Duration::from_secs(125));
        assert!(soon.contains("minute"), "{soon}");
    }
}
