//! `icrl-sweep`: grids of training runs, resumable, on this machine or a
//! cluster's scheduler, aggregated into tables and figures.
//!
//! - `icrl-sweep plan sweeps/X.toml`: the points, numbered, with ids and folders.
//! - `icrl-sweep run sweeps/X.toml [--jobs J]`: every unfinished point, J at a time.
//! - `icrl-sweep run sweeps/X.toml --index I`: exactly point I (the scheduler contract).
//! - `icrl-sweep slurm sweeps/X.toml [--partition P --time T --cpus C --max-parallel K] [--submit]`.
//! - `icrl-sweep report sweeps/X.toml`: `summary.csv`, `summary.json` and figures.
//!
//! Exit codes: 0 success, 1 a point failed or is held by another process
//! (`run --index`: 3 when held), 2 bad input.

/// As in `icrl-train`: mimalloc keeps freed pages for reuse (docs/PERFORMANCE.md).
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use icrl_sweep::local::{run_all, LocalOptions, EXIT_BUSY};
use icrl_sweep::point::{run_point, Outcome, PointOptions, Progress};
use icrl_sweep::slurm::{array_script, report_script, submit, write_script, SlurmOptions};
use icrl_sweep::{Error, Plan};

/// Grids of ICRL training runs: plan, run (locally or on a scheduler), resume, report.
#[derive(Parser)]
#[command(name = "icrl-sweep", version)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(clap::Args)]
struct Common {
    /// The sweep file (sweeps/*.toml).
    file: PathBuf,
    /// The folder the sweep file's relative paths (base, results_dir, runs_dir) start from.
    #[arg(long, default_value = ".")]
    root: PathBuf,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the points in order with their ids, folders and status; check every override.
    Plan {
        #[command(flatten)]
        common: Common,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run every unfinished point (J at a time), or exactly one with --index.
    Run {
        #[command(flatten)]
        common: Common,
        /// Points at once; the cores are split between them.
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Training threads per point; default: the cores divided by --jobs.
        #[arg(long)]
        threads: Option<usize>,
        /// Run exactly this point (for schedulers: $SLURM_ARRAY_TASK_ID, $JOB_COMPLETION_INDEX).
        #[arg(long)]
        index: Option<usize>,
        /// Run a sweep larger than its max_points.
        #[arg(long)]
        yes: bool,
        /// Machine-readable progress lines on stderr (what the local runner reads from its children).
        #[arg(long, hide = true)]
        progress_lines: bool,
        /// Do not write the report after a local run.
        #[arg(long)]
        no_report: bool,
    },
    /// Write (and with --submit, submit) an sbatch job array for the sweep and its report job.
    Slurm {
        #[command(flatten)]
        common: Common,
        /// The partition.
        #[arg(long)]
        partition: Option<String>,
        /// Time limit per point.
        #[arg(long, default_value = "04:00:00")]
        time: String,
        /// CPUs per point (also its training threads).
        #[arg(long, default_value_t = 2)]
        cpus: usize,
        /// Memory per point (e.g. 8G).
        #[arg(long)]
        mem: Option<String>,
        /// At most this many points at once.
        #[arg(long)]
        max_parallel: Option<usize>,
        /// Where to write the array script; default: <runs_dir>/<name>/array.sbatch.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write only the report job, to run after this job id (the array's).
        #[arg(long, value_name = "JOBID")]
        after: Option<String>,
        /// Submit the array and a report job that runs after it.
        #[arg(long)]
        submit: bool,
        /// With --submit: wait for the report job to end (sbatch --wait).
        #[arg(long)]
        wait: bool,
        /// The icrl-sweep binary the jobs run; default: this one.
        #[arg(long)]
        exe: Option<PathBuf>,
        /// Allow a sweep larger than its max_points.
        #[arg(long)]
        yes: bool,
    },
    /// Aggregate the finished points into summary.csv, summary.json and figures.
    Report {
        #[command(flatten)]
        common: Common,
    },
}

fn load(c: &Common) -> anyhow::Result<Plan> {
    Ok(Plan::load(&c.file, &c.root)?)
}

/// [`load`] for the commands that only read results: no data folder needed.
fn load_for_reading(c: &Common) -> anyhow::Result<Plan> {
    Ok(Plan::load_for_reading(&c.file, &c.root)?)
}

fn main() -> ExitCode {
    if let Some(problem) = icrl_trainer::process::thread_settings_problem() {
        eprintln!("error: {problem}");
        return ExitCode::from(2);
    }
    icrl_trainer::process::configure(); // before any thread starts
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            let bad = e.chain().any(|c| c.downcast_ref::<Error>().is_some_and(Error::is_bad_input));
            ExitCode::from(if bad { 2 } else { 1 })
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Cmd::Plan { common, json } => {
            let plan = load_for_reading(&common)?;
            let mut rows = Vec::new();
            for p in &plan.points {
                let status = match icrl_sweep::summary::read(&plan, p) {
                    Ok(None) => "todo".to_string(),
                    Ok(Some(s)) => format!("{:?}", s.status).to_lowercase(),
                    Err(e) => format!("bad summary: {e}"),
                };
                rows.push(serde_json::json!({
                    "index": p.index, "id": p.id, "status": status,
                    "summary": plan.summary_path(p), "run": plan.run_dir(p),
                    "overrides": icrl_sweep::summary::override_lines(p),
                }));
            }
            if json {
                icrl_env::say!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                icrl_env::say!(
                    "{}: {} points (results {}, runs {})",
                    plan.sweep.name,
                    plan.points.len(),
                    plan.results_dir().display(),
                    plan.root.join(&plan.sweep.runs_dir).join(&plan.sweep.name).display()
                );
                for (p, r) in plan.points.iter().zip(&rows) {
                    icrl_env::say!(
                        "{:>4}  {:<40} {}",
                        p.index,
                        p.id,
                        r["status"].as_str().unwrap_or("")
                    );
                }
                if let Err(e) = plan.check_size(false) {
                    icrl_env::say!("note: {e}");
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Run { common, jobs, threads, index, yes, progress_lines, no_report } => {
            let plan = load(&common)?;
            if let Some(i) = index {
                // Machine lines only for the local runner that asks for them:
                // in a scheduler's log the trainer's own progress (a plain
                // line every 30 s when stderr is not a terminal) is what a
                // person reads.
                let progress = if progress_lines { Progress::Lines } else { Progress::Bar };
                let opts = PointOptions { threads: threads.unwrap_or(0), progress };
                let id = plan.point(i)?.id.clone();
                return match run_point(&plan, i, &opts) {
                    Ok(Outcome::AlreadyDone) => {
                        eprintln!("point {i} ({id}) is finished: nothing to do");
                        Ok(ExitCode::SUCCESS)
                    }
                    Ok(Outcome::Finished(s)) => {
                        for e in &s.evals {
                            eprintln!(
                                "point {i} ({id}) {:?} {:?}: zero-shot {}, one-shot {}",
                                e.split, e.pairing, e.zero_shot, e.one_shot
                            );
                        }
                        eprintln!("wrote {}", plan.summary_path(plan.point(i)?).display());
                        Ok(ExitCode::SUCCESS)
                    }
                    Err(e @ Error::Busy { .. }) => {
                        eprintln!("error: {e}");
                        Ok(ExitCode::from(EXIT_BUSY as u8))
                    }
                    Err(e) => Err(e.into()),
                };
            }
            plan.check_size(yes)?;
            let exe =
                std::env::current_exe().context("while finding this binary to start the points")?;
            let report = run_all(&plan, &LocalOptions { jobs, threads, exe })?;
            eprintln!(
                "{}: {} ran, {} already finished, {} failed, {} held elsewhere",
                plan.sweep.name,
                report.ran.len(),
                report.skipped.len(),
                report.failed.len(),
                report.busy.len()
            );
            for (id, e) in &report.failed {
                eprintln!("  failed {id}: {e}");
            }
            if !no_report {
                let (_, files) = icrl_sweep::results::write(&plan)?;
                eprintln!(
                    "report: {}",
                    files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")
                );
            }
            Ok(if report.failed.is_empty() && report.busy.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Cmd::Slurm {
            common,
            partition,
            time,
            cpus,
            mem,
            max_parallel,
            out,
            after,
            submit: go,
            wait,
            exe,
            yes,
        } => {
            let plan = load(&common)?;
            plan.check_size(yes)?;
            let exe = match exe {
                Some(e) => e,
                None => std::env::current_exe()
                    .context("while finding this binary for the job scripts")?,
            };
            let opts = SlurmOptions { partition, time, cpus, mem, max_parallel, exe };
            // The jobs' logs go here: Slurm does not create the folder of --output.
            let dir = plan.root.join(&plan.sweep.runs_dir).join(&plan.sweep.name);
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            let report_path = dir.join("report.sbatch");
            if let Some(id) = after {
                let path = write_script(
                    &out.unwrap_or(report_path),
                    &report_script(&plan, &opts, Some(&id))?,
                )?;
                icrl_env::say!("{}", path.display());
                return Ok(ExitCode::SUCCESS);
            }
            let array = write_script(
                &out.unwrap_or_else(|| dir.join("array.sbatch")),
                &array_script(&plan, &opts)?,
            )?;
            if !go {
                icrl_env::say!("{}", array.display());
                eprintln!("submit with: sbatch {}   (then: icrl-sweep slurm {} --after JOBID, and sbatch the report job)", array.display(), common.file.display());
                return Ok(ExitCode::SUCCESS);
            }
            let array_id = submit(&array, &[])?;
            let report =
                write_script(&report_path, &report_script(&plan, &opts, Some(&array_id))?)?;
            eprintln!("submitted the array as job {array_id}; the report runs after it");
            let report_id = submit(&report, if wait { &["--wait"] } else { &[] })?;
            icrl_env::say!("{array_id} {report_id}");
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Report { common } => {
            let plan = load_for_reading(&common)?;
            let (report, files) = icrl_sweep::results::write(&plan)?;
            eprintln!(
                "{}: {} of {} points finished, {} failed, {} missing",
                report.sweep,
                report.done,
                report.points,
                report.failed.len(),
                report.missing.len()
            );
            for (id, e) in &report.failed {
                eprintln!("  failed {id}: {e}");
            }
            for id in &report.missing {
                eprintln!("  missing {id}");
            }
            for g in report.groups.iter() {
                let ci = g.one_shot.half_width.map_or(String::new(), |h| format!("± {h:.4}"));
                icrl_env::say!(
                    "{:<40} {:>5} {:>5}  one-shot {:.4} {ci}  ({} seed{})",
                    icrl_sweep::report::label_of(&g.coords),
                    g.split.to_string(),
                    g.pairing.to_string(),
                    g.one_shot.mean,
                    g.one_shot.n,
                    if g.one_shot.n == 1 { "" } else { "s" }
                );
            }
            for f in files {
                eprintln!("wrote {}", f.display());
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
