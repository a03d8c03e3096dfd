//! `icrl-run check`: the regression gate over model folders, with its exit
//! codes (1 regressed, 2 bad input, 3 skipped).

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use icrl_runtime::SealRule;

use crate::load::refuse_contradiction;
use crate::Exit;

/// The arguments of `icrl-run check`.
#[derive(Args)]
pub struct CheckArgs {
    /// Model folders (the layout of models/).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Tolerance on every recorded mean distance; default: eval.json's,
    /// else 2e-5 (at most 1e-3).
    #[arg(long)]
    tolerance: Option<f64>,
    /// Tolerance on each step of the one-shot curve; default: eval.json's,
    /// else 2e-5 (at most 1e-3).
    #[arg(long)]
    curve_tolerance: Option<f64>,
    /// Check model files that carry no integrity seal (with a warning)
    /// instead of refusing them as bad input.
    #[arg(long)]
    allow_unsealed: bool,
    /// Exit 0 even when some models could not be re-run here (an Omniglot
    /// model without OMNIGLOT_DIR); without it a skip exits 3.
    #[arg(long)]
    allow_skips: bool,
    /// Print JSON instead of lines.
    #[arg(long)]
    json: bool,
}

/// Runs `icrl-run check`.
pub fn run(args: CheckArgs, rule: SealRule) -> Result<()> {
    let CheckArgs { dirs, tolerance, curve_tolerance, allow_unsealed, allow_skips, json } = args;

    refuse_contradiction(rule, allow_unsealed)?;
    let opts =
        icrl_runtime::report::check::CheckOptions { tolerance, curve_tolerance, allow_unsealed };
    gate(&dirs, &opts, allow_skips, json)
}

/// Exit code of `check` when a figure regressed (bad input is 2, as everywhere).
const EXIT_REGRESSED: u8 = 1;
/// Exit code of `check` when every model checked passed but some could not
/// be re-run here: a skip is not a pass.
const EXIT_SKIPPED: u8 = 3;

/// Checks every folder, prints each verdict and exits as the gate does.
fn gate(
    dirs: &[PathBuf],
    opts: &icrl_runtime::report::check::CheckOptions,
    allow_skips: bool,
    json: bool,
) -> Result<()> {
    use icrl_runtime::report::check::{check_model, Status};
    // `icrl-run check models/*` also names models/README.md: files are not model folders.
    let (files, dirs): (Vec<&PathBuf>, Vec<&PathBuf>) = dirs.iter().partition(|d| d.is_file());
    for f in files {
        eprintln!("note: {} is a file, not a model folder: ignored", f.display());
    }
    if dirs.is_empty() {
        return Err(icrl_runtime::Error::BadInput("no model folder to check".into()).into());
    }
    for d in &dirs {
        crate::load::check_trust(&d.join("model.onnx"))?;
    }
    let results: Vec<_> = dirs.iter().map(|d| check_model(d, opts)).collect();
    for r in results.iter().filter(|r| r.kind.is_some() && !r.sealed) {
        let file = Path::new(&r.dir).join("model.onnx").display().to_string();
        eprintln!("warning: {}", icrl_runtime::seal_rule::unsealed_warning(&file));
    }
    let count = |s: Status| results.iter().filter(|r| r.status == s).count();
    let (pass, regressed, bad, skipped) = (
        count(Status::Pass),
        count(Status::Regressed),
        count(Status::BadInput),
        count(Status::Skipped),
    );
    if json {
        let out = serde_json::json!({"models": results, "passed": pass, "regressed": regressed, "bad_input": bad, "skipped": skipped});
        icrl_env::say!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for r in &results {
            for f in &r.figures {
                let verdict = if f.pass { "ok" } else { "REGRESSED" };
                icrl_env::say!(
                    "{:<9} {} {}: {:.6} now, {:.6} recorded, tolerance {:.1e}",
                    verdict,
                    r.dir,
                    f.figure,
                    f.now,
                    f.recorded,
                    f.tolerance
                );
            }
            let status = match r.status {
                Status::Pass => "PASS",
                Status::Regressed => "REGRESSED",
                Status::BadInput => "BAD INPUT",
                Status::Skipped => "SKIPPED",
            };
            icrl_env::say!(
                "{status} {}{}",
                r.dir,
                r.message.as_ref().map_or(String::new(), |m| format!(": {m}"))
            );
        }
        icrl_env::say!("{pass} passed, {regressed} regressed, {bad} bad input, {skipped} skipped");
    }
    if bad > 0 {
        return Err(icrl_runtime::Error::BadInput(format!(
            "{bad} model folder(s) could not be checked"
        ))
        .into());
    }
    if regressed > 0 {
        return Err(Exit(EXIT_REGRESSED, format!("{regressed} model(s) regressed")).into());
    }
    if skipped > 0 && !allow_skips {
        return Err(Exit(
            EXIT_SKIPPED,
            format!(
                "{skipped} model(s) skipped, not checked (set OMNIGLOT_DIR, or --allow-skips to \
                 accept the skips)"
            ),
        )
        .into());
    }
    Ok(())
}
