//! `icrl-run --demo F` (the command without a subcommand): the policy writes
//! the demo's query after its demonstration, or plays its own attempts at it;
//! JSON, a table and a picture.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use icrl_env::DemoFile;
use icrl_runtime::{IcrlPolicy, SealRule};

use crate::load::{load, load_icrl};

/// The arguments of `icrl-run` without a subcommand.
#[derive(Args)]
pub struct RunArgs {
    /// The policy (.onnx); default: the model shipped with the binary.
    #[arg(long)]
    model: Option<PathBuf>,
    /// The demo file (docs/demo-format.md).
    #[arg(long)]
    demo: Option<PathBuf>,
    /// Also render to this PNG: the demonstration | the query goal | the written character over the faded goal.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Learn from its own rewards instead: play N attempts at the demo's
    /// query with no demonstration, each after the attempts before it and
    /// their rewards (default model: the shipped attempts model,
    /// models/tiny-attempts-synthetic); prints a table of the attempts, the
    /// JSON with --json, and with --png the goal | attempt 1 | ... | attempt N.
    #[arg(long, value_name = "N", requires = "demo")]
    attempts: Option<usize>,
    /// With --attempts: print JSON instead of a table.
    #[arg(long, requires = "attempts")]
    json: bool,
}

/// Runs `icrl-run --demo F`: writes the demo's query (or, with --attempts, plays
/// its own attempts at it).
pub fn run(run: RunArgs, rule: SealRule) -> Result<()> {
    let demo_path = run
        .demo
        .context(
            "give --demo FILE, or a subcommand: eval, maml, compare, check, bless, \
             gallery, seal, info (see --help)",
        )
        .map_err(|e| anyhow::Error::from(icrl_runtime::Error::BadInput(e.to_string())))?;
    let demo = DemoFile::read(&demo_path)?;
    if let Some(n) = run.attempts {
        let policy = match &run.model {
            Some(p) => load_icrl(p, rule)?,
            None => {
                crate::load::check_built_in(icrl_runtime::shipped::ATTEMPTS_MODEL_NAME)?;
                icrl_runtime::attempts_policy()?
            }
        };
        return attempts(&policy, &demo, n, run.png.as_deref(), run.json);
    }
    let policy = load(&run.model, rule)?;
    let out = icrl_runtime::run_demo(&policy, &demo)?;
    if let Some(png) = &run.png {
        render(&demo, &out, png)?;
    }
    icrl_env::say!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

/// `icrl-run --demo F --attempts N`: the attempts at the demo's query, as a
/// table (or JSON) and a picture.
fn attempts(
    policy: &IcrlPolicy,
    demo: &DemoFile,
    n: usize,
    png: Option<&Path>,
    json: bool,
) -> Result<()> {
    let out = icrl_runtime::run_attempts(policy, demo, n)?;
    if json {
        icrl_env::say!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        icrl_env::say!(
            "{n} attempts at the demo's query, no demonstration, each after the attempts before it and their rewards:"
        );
        for (k, a) in out.iter().enumerate() {
            icrl_env::say!(
                "attempt {}: mean distance {:.4} per step to the expert's actions",
                k + 1,
                a.distance.unwrap_or(f64::NAN)
            );
        }
    }
    if let Some(path) = png {
        use icrl_env::shared::caption::titled_row;
        use icrl_env::shared::picture::{panel, save_png};
        let side = 192u32;
        let all: Vec<Vec<bool>> = out.iter().map(|a| icrl_env::stroke_starts(&a.actions)).collect();
        let titles: Vec<String> = (1..=n).map(|k| format!("attempt {k}")).collect();
        let mut panels = vec![(panel(&demo.query_goal(), side, None), "goal")];
        for ((a, l), t) in out.iter().zip(&all).zip(&titles) {
            panels.push((panel(&demo.query_goal(), side, Some((&a.pens, l))), t.as_str()));
        }
        let curve: Vec<String> =
            out.iter().map(|a| format!("{:.3}", a.distance.unwrap_or(f64::NAN))).collect();
        let caption = [format!(
            "mean distance per step, attempt 1 to {n}: {} (no demonstration; the rewards are its only teacher)",
            curve.join(", ")
        )];
        let strokes = all.iter().map(|l| l.iter().filter(|&&x| x).count()).max().unwrap_or(1);
        save_png(&titled_row(&panels, &caption, strokes), path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

fn render(demo: &DemoFile, out: &icrl_runtime::DemoRollout, path: &Path) -> Result<()> {
    use icrl_env::shared::caption::titled_row;
    use icrl_env::shared::picture::{panel, save_png};
    let side = 256u32;
    let demo_lifts = icrl_env::stroke_starts(&demo.demonstration.actions);
    let lifts = icrl_env::stroke_starts(&out.actions);
    let written = match out.distance {
        Some(d) => format!("written: mean distance {d:.3} per step to the expert's actions"),
        None => "written: the query's drawing is unknown, so no distance".to_string(),
    };
    let caption =
        [written, format!("demonstration: {:.3} (its own stroke noise)", out.demo_distance)];
    let count = |l: &[bool]| l.iter().filter(|&&x| x).count();
    let strokes = count(&lifts).max(count(&demo_lifts));
    let pic = titled_row(
        &[
            (
                panel(&demo.demo_goal(), side, Some((&demo.demonstration.pens, &demo_lifts))),
                "demonstration",
            ),
            (panel(&demo.query_goal(), side, None), "goal"),
            (panel(&demo.query_goal(), side, Some((&out.pens, &lifts))), "written"),
        ],
        &caption,
        strokes,
    );
    save_png(&pic, path)?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
