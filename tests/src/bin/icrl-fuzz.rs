//! `icrl-fuzz`: the long run of the fuzz harness (`icrl_tests::fuzz`).
//!
//! `cargo run -p icrl-tests --bin icrl-fuzz -- --cases 1000000 --seed 1
//! --record docs/fuzz-run.json` prints a table per target (cases, accepted,
//! refused by the seal, by tract, by the project's validation), writes the
//! same counts with the command, the revision and the host as a JSON record,
//! and exits 1 when any case panicked or a damaged sealed model was accepted
//! (each failure with its seed and case index, which `--start I --cases 1`
//! replays).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::Parser;
use icrl_tests::fuzz::{run, Cause, Corpus, Target};

/// The fuzz harness's long run.
#[derive(Parser)]
#[command(name = "icrl-fuzz")]
struct Cli {
    /// Cases to run.
    #[arg(long, default_value_t = 100_000)]
    cases: u64,
    /// The run's seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The first case's index (to replay a failure).
    #[arg(long, default_value_t = 0)]
    start: u64,
    /// Worker threads; default: the machine's cores.
    #[arg(long)]
    threads: Option<usize>,
    /// The repository root (where examples/, models/ and sweeps/ are).
    #[arg(long, default_value = ".")]
    root: PathBuf,
    /// Also write the run's record (command, revision, counts) as JSON here.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Before each case, write its index to FILE.wN (worker N): a crash that
    /// takes the process down names its case, to replay with --start.
    #[arg(long, value_name = "FILE")]
    trace: Option<PathBuf>,
}

/// `git rev-parse HEAD` of the root, with `-dirty` when the tree has changes.
fn revision(root: &std::path::Path) -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(root)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match (git(&["rev-parse", "HEAD"]), git(&["status", "--porcelain", "--untracked-files=no"])) {
        (Some(rev), Some(changes)) if changes.is_empty() => rev,
        (Some(rev), Some(_)) => format!("{rev}-dirty"),
        _ => "unknown".into(),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let corpus = match Corpus::load(&cli.root) {
        Ok(c) => Arc::new(c),
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    let threads =
        cli.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = indicatif::ProgressBar::new(cli.cases);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} cases  [{elapsed_precise} < {eta_precise}, {per_sec}]",
        )
        .expect("valid template"),
    );
    bar.set_draw_target(indicatif::ProgressDrawTarget::stderr_with_hz(2));
    let ticker = bar.clone();
    let t0 = std::time::Instant::now();
    let on_case = Arc::new(move || ticker.inc(1));
    let tally = run(corpus, cli.seed, cli.start, cli.cases, threads, on_case, cli.trace.clone());
    bar.finish_and_clear();
    println!(
        "seed {}, cases {}..{}, {threads} threads, {:.0} s",
        cli.seed,
        cli.start,
        cli.start + cli.cases,
        t0.elapsed().as_secs_f64()
    );
    let cause = |t: Target, c: Cause| tally.causes.get(&(t, c)).copied().unwrap_or(0);
    println!(
        "{:<18} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "target", "cases", "accepted", "refused", "by seal", "by tract", "by checks"
    );
    let mut targets = Vec::new();
    for t in Target::ALL {
        let (n, a, r) = tally.per_target.get(&t).copied().unwrap_or_default();
        let (bs, bt, bv) =
            (cause(t, Cause::Seal), cause(t, Cause::Tract), cause(t, Cause::Validation));
        println!("{:<18} {n:>10} {a:>10} {r:>10} {bs:>10} {bt:>10} {bv:>10}", format!("{t:?}"));
        targets.push(serde_json::json!({
            "target": format!("{t:?}"), "cases": n, "accepted": a, "refused": r,
            "refused_by_seal": bs, "refused_by_tract": bt, "refused_by_validation": bv,
        }));
    }
    let panics = tally
        .failures
        .iter()
        .filter(|f| matches!(f.2, icrl_tests::fuzz::Outcome::Panicked(_)))
        .count();
    let count = |f: fn(&icrl_tests::fuzz::Outcome) -> bool| {
        tally.failures.iter().filter(|x| f(&x.2)).count()
    };
    let damaged = count(|o| matches!(o, icrl_tests::fuzz::Outcome::DamageAccepted));
    let broken = count(|o| matches!(o, icrl_tests::fuzz::Outcome::Broken(_)));
    println!("{} cases, {panics} panics, {damaged} damaged models accepted, {broken} other broken promises; {} panics inside tract caught at the boundary and refused", tally.cases, tally.caught_panics);
    if let Some(path) = &cli.record {
        let record = serde_json::json!({
            "command": std::env::args().collect::<Vec<_>>().join(" "),
            "revision": revision(&cli.root),
            "seed": cli.seed, "start": cli.start, "cases": tally.cases, "threads": threads,
            "seconds": t0.elapsed().as_secs_f64(),
            "cpus": std::thread::available_parallelism().map_or(1, |n| n.get()),
            "panics": panics, "damaged_models_accepted": damaged, "broken_promises": broken,
            "caught_tract_panics": tally.caught_panics,
            "targets": targets,
        });
        let text = serde_json::to_string_pretty(&record).expect("a record serialises") + "\n";
        if let Err(e) = icrl_env::shared::io::write_atomic(path, text.as_bytes()) {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
        eprintln!("wrote {}", path.display());
    }
    for (i, t, o) in tally.failures.iter().take(20) {
        println!("FAIL case {i} ({t:?}, seed {}): {o:?}; replay: icrl-fuzz --seed {} --start {i} --cases 1", cli.seed, cli.seed);
    }
    if tally.failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
