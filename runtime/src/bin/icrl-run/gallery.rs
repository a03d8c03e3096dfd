//! `icrl-run gallery`: what several models write on the same tasks, as a PNG.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use icrl_env::Split;
use icrl_runtime::{EvalSpec, SealRule};

use crate::load::load_icrl;

/// The arguments of `icrl-run gallery`.
#[derive(Args)]
pub struct GalleryArgs {
    /// The policies (.onnx), one column each.
    #[arg(long, required = true, num_args = 1..)]
    models: Vec<PathBuf>,
    /// A column title per model (repeat the flag); default: each model's run folder.
    #[arg(long = "label")]
    labels: Vec<String>,
    /// Tasks (rows).
    #[arg(long, default_value_t = 6)]
    tasks: usize,
    /// train (the first model's pretraining pool) or test (held out).
    #[arg(long, default_value = "test")]
    split: Split,
    /// Seed of the tasks.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Side of a cell in pixels.
    #[arg(long, default_value_t = 160)]
    side: u32,
    /// Show each model's own attempts 1..N instead (no demonstration; each
    /// attempt after its earlier ones and their rewards).
    #[arg(long, value_name = "N")]
    attempts: Option<usize>,
    /// With --attempts: Gaussian noise of this deviation on the actions of
    /// every attempt but the last (exploration, as `eval --attempt-noise`).
    #[arg(long, value_name = "SD", default_value_t = 0.0, requires = "attempts")]
    attempt_noise: f32,
    /// The PNG to write.
    #[arg(long)]
    png: PathBuf,
    /// Print the distances as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `icrl-run gallery`.
pub fn run(args: GalleryArgs, rule: SealRule) -> Result<()> {
    let GalleryArgs {
        models,
        labels,
        tasks,
        split,
        seed,
        side,
        attempts,
        attempt_noise,
        png,
        json,
    } = args;

    if !labels.is_empty() && labels.len() != models.len() {
        return Err(icrl_runtime::Error::BadInput(format!(
            "{} --label for {} --models: give one per model or none",
            labels.len(),
            models.len()
        ))
        .into());
    }
    let loaded = models
        .iter()
        .enumerate()
        .map(|(i, p)| {
            Ok((
                labels
                    .get(i)
                    .cloned()
                    .unwrap_or_else(|| icrl_runtime::report::gallery::default_label(p)),
                load_icrl(p, rule)?,
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let spec = EvalSpec::new(split, tasks, seed);
    if let Some(n) = attempts {
        let (g, pic) =
            icrl_runtime::report::gallery::attempt_gallery(&loaded, &spec, n, attempt_noise, side)
                .context("while drawing the attempts gallery")?;
        icrl_env::shared::picture::save_png(&pic, &png)?;
        if json {
            icrl_env::say!("{}", serde_json::to_string_pretty(&g)?);
        } else {
            eprintln!("wrote {}", png.display());
        }
        return Ok(());
    }
    let (g, pic) = icrl_runtime::report::gallery::gallery(&loaded, &spec, side)
        .context("while drawing the gallery")?;
    icrl_env::shared::picture::save_png(&pic, &png)?;
    eprintln!("wrote {}", png.display());
    if json {
        icrl_env::say!("{}", serde_json::to_string_pretty(&g)?);
    } else {
        for (label, j) in g.models.iter().zip(0..) {
            let mean = g.distances.iter().map(|r| r[j]).sum::<f64>() / g.distances.len() as f64;
            icrl_env::say!("{label}: mean distance {mean:.4} over {} tasks", g.distances.len());
        }
    }
    Ok(())
}
