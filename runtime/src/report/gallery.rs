//! A gallery of what several models write on the same tasks (the paper's
//! appendix C, Figs. 10-11): one row per task, its demonstration and the
//! query's goal first, then one column per model, each cell the character
//! the model wrote closed loop over the faded goal, captioned with its mean
//! per-step distance.

use std::path::Path;

use icrl_env::shared::picture::panel;
use icrl_env::DemoFile;
use image::{Rgb, RgbImage};
use plotters::prelude::*;

use crate::demo_rollout::run_demo;
use crate::error::{Error, Result};
use crate::icrl::IcrlPolicy;
use crate::policy_eval::{task_set, EvalSpec};

/// Height of the title row and of each caption strip, in pixels.
const STRIP: u32 = 24;

/// What the models wrote: `distances[task][model]`, closed loop.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Gallery {
    /// The models' labels, in column order.
    pub models: Vec<String>,
    /// Mean per-step distance of each model on each task.
    pub distances: Vec<Vec<f64>>,
}

/// Rolls every model out on `spec.tasks` tasks (drawn as `icrl-run eval`
/// draws them, from the first model's data source) and draws the gallery
/// with cells of `side` pixels.
pub fn gallery(
    models: &[(String, IcrlPolicy)],
    spec: &EvalSpec,
    side: u32,
) -> Result<(Gallery, RgbImage)> {
    let (_, first) = models
        .first()
        .ok_or_else(|| Error::BadInput("a gallery needs at least one model".into()))?;
    if spec.tasks == 0 || side < 32 {
        return Err(Error::BadInput(
            "a gallery needs at least one task and cells of at least 32 pixels".into(),
        ));
    }
    let (h, s) = (first.info().horizon, first.info().image_size);
    if let Some((label, _)) =
        models.iter().find(|(_, m)| m.info().horizon != h || m.info().image_size != s)
    {
        return Err(Error::BadInput(format!("{label} has another horizon or image size than the first model ({h} steps, {s} px): one gallery shows one environment")));
    }
    let set = task_set(first.info(), spec)?;
    let cols = models.len() as u32 + 2;
    let (w, ht) = (cols * side, STRIP + spec.tasks as u32 * (side + STRIP));
    let mut pic = RgbImage::from_pixel(w, ht, Rgb([255, 255, 255]));
    let mut captions =
        vec![Caption::new(0, 0, "demonstration", ""), Caption::new(side, 0, "goal", "")];
    captions.extend(
        models
            .iter()
            .enumerate()
            .map(|(j, (label, _))| Caption::new((j as u32 + 2) * side, 0, label, "")),
    );
    let mut distances = Vec::new();
    for (i, tasks) in set.tasks.iter().enumerate() {
        let pair: [icrl_env::Task; 2] = [tasks[0].clone(), tasks[1].clone()];
        let demo = DemoFile::from_tasks(
            &pair,
            &set.env,
            spec.seed.wrapping_add(i as u64),
            format!("gallery task {i}"),
        )?;
        let y = STRIP + i as u32 * (side + STRIP);
        let demo_lifts: Vec<bool> =
            demo.demonstration.actions.iter().map(|a| a[2] >= 0.5).collect();
        image::imageops::replace(
            &mut pic,
            &panel(&demo.demo_goal(), side, Some((&demo.demonstration.pens, &demo_lifts))),
            0,
            y as i64,
        );
        image::imageops::replace(
            &mut pic,
            &panel(&demo.query_goal(), side, None),
            side as i64,
            y as i64,
        );
        let mut row = Vec::new();
        for (j, (_, model)) in models.iter().enumerate() {
            let out = run_demo(model, &demo)?;
            let lifts: Vec<bool> =
                out.actions.iter().enumerate().map(|(t, a)| t == 0 || a[2] >= 0.5).collect();
            let x = (j as u32 + 2) * side;
            image::imageops::replace(
                &mut pic,
                &panel(&demo.query_goal(), side, Some((&out.pens, &lifts))),
                x as i64,
                y as i64,
            );
            let d = out
                .distance
                .ok_or_else(|| Error::BadInput("the gallery's tasks carry their targets".into()))?;
            captions.push(Caption::new(x, y + side, &format!("d = {d:.3}"), ""));
            row.push(d);
        }
        distances.push(row);
    }
    write_captions(&mut pic, &captions, side)?;
    Ok((Gallery { models: models.iter().map(|(l, _)| l.clone()).collect(), distances }, pic))
}

/// What the models wrote in their own attempts: `distances[task][model][k]`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AttemptGallery {
    /// The models' labels, in column-group order.
    pub models: Vec<String>,
    /// The number of attempts per model and task.
    pub attempts: usize,
    /// Mean per-step distance of each model's attempt `k` on each task.
    pub distances: Vec<Vec<Vec<f64>>>,
}

/// Learning from rewards as a picture: one row per task, its goal first, then
/// for each model its attempts 1..`attempts` side by side (no demonstration;
/// each attempt after the model's own earlier ones and their rewards), each
/// cell the character written over the faded goal with its distance.
///
/// With `explore > 0`, every attempt but the last carries Gaussian noise of
/// that deviation on its actions ([`icrl_env::Explore`]), as in
/// `icrl-run eval --attempt-noise`.
pub fn attempt_gallery(
    models: &[(String, IcrlPolicy)],
    spec: &EvalSpec,
    attempts: usize,
    explore: f32,
    side: u32,
) -> Result<(AttemptGallery, RgbImage)> {
    let (_, first) = models
        .first()
        .ok_or_else(|| Error::BadInput("a gallery needs at least one model".into()))?;
    if spec.tasks == 0 || side < 32 || attempts == 0 {
        return Err(Error::BadInput(
            "an attempts gallery needs a task, an attempt and cells of at least 32 pixels".into(),
        ));
    }
    for (label, m) in models {
        let i = m.info();
        let fits = i.episodes_held();
        if attempts > fits || i.horizon != first.info().horizon {
            return Err(Error::BadInput(format!(
                "{label} holds {fits} episodes of {} steps; the gallery asks for {attempts} of {}",
                i.horizon,
                first.info().horizon
            )));
        }
    }
    let set = task_set(first.info(), spec)?;
    let cols = (models.len() * attempts) as u32 + 1;
    let (w, ht) = (cols * side, STRIP + spec.tasks as u32 * (side + STRIP));
    let mut pic = RgbImage::from_pixel(w, ht, Rgb([255, 255, 255]));
    let mut captions = vec![Caption::new(0, 0, "goal", "")];
    for (j, (label, _)) in models.iter().enumerate() {
        for k in 0..attempts {
            let x = (1 + j * attempts + k) as u32 * side;
            captions.push(Caption::new(x, 0, label, &format!(": attempt {}", k + 1)));
        }
    }
    let mut distances = Vec::new();
    for (i, tasks) in set.tasks.iter().enumerate() {
        let seq = vec![tasks[0].clone(); attempts];
        let y = STRIP + i as u32 * (side + STRIP);
        let mut row = Vec::new();
        for (j, (_, model)) in models.iter().enumerate() {
            let actors = vec![icrl_env::Actor::Policy; attempts];
            let seed = spec.seed.wrapping_add(i as u64);
            let mut player = icrl_env::Explore::new(model.session(), explore, attempts - 1, seed)?;
            let recs = icrl_env::rollout(&seq, &actors, &mut player, &set.env, seed)?;
            if j == 0 {
                image::imageops::replace(&mut pic, &panel(&recs[0].goal, side, None), 0, y as i64);
            }
            for (k, r) in recs.iter().enumerate() {
                let lifts: Vec<bool> =
                    r.actions.iter().enumerate().map(|(t, a)| t == 0 || a.is_lift()).collect();
                let x = (1 + j * attempts + k) as u32 * side;
                image::imageops::replace(
                    &mut pic,
                    &panel(&r.goal, side, Some((&r.pens, &lifts))),
                    x as i64,
                    y as i64,
                );
                captions.push(Caption::new(x, y + side, &format!("d = {:.3}", r.distance()), ""));
            }
            row.push(recs.iter().map(|r| r.distance()).collect());
        }
        distances.push(row);
    }
    write_captions(&mut pic, &captions, side)?;
    let labels = models.iter().map(|(l, _)| l.clone()).collect();
    Ok((AttemptGallery { models: labels, attempts, distances }, pic))
}

/// A column title: a label, shortened with an ellipsis when the cell is too
/// narrow for it, then a suffix that is always written whole (a run folder's
/// name can be far wider than a 160-pixel cell, the attempt number must stay
/// legible).
struct Caption {
    x: u32,
    y: u32,
    label: String,
    suffix: String,
}

impl Caption {
    fn new(x: u32, y: u32, label: &str, suffix: &str) -> Self {
        Caption { x, y, label: label.to_owned(), suffix: suffix.to_owned() }
    }

    /// The longest text `label…suffix` (or the whole caption) that `fits`.
    fn fitted(&self, fits: impl Fn(&str) -> bool) -> String {
        let whole = format!("{}{}", self.label, self.suffix);
        if fits(&whole) {
            return whole;
        }
        let chars: Vec<char> = self.label.chars().collect();
        (0..chars.len())
            .rev()
            .map(|n| format!("{}…{}", chars[..n].iter().collect::<String>(), self.suffix))
            .find(|t| fits(t))
            .unwrap_or_else(|| self.suffix.trim_start_matches(": ").to_owned())
    }
}

/// Draws each caption into the strip of its cell (`width` pixels wide);
/// nothing when no font is found.
fn write_captions(pic: &mut RgbImage, captions: &[Caption], width: u32) -> Result<()> {
    if !icrl_env::shared::plot::ensure_font() {
        return Ok(());
    }
    let (w, h) = pic.dimensions();
    let root = BitMapBackend::with_buffer(pic.as_mut(), (w, h)).into_drawing_area();
    let style = ("sans-serif", (STRIP - 8) as f64).into_font().color(&BLACK);
    let room = width.saturating_sub(10);
    let fits = |t: &str| root.estimate_text_size(t, &style).is_ok_and(|(tw, _)| tw <= room);
    for c in captions {
        let text = c.fitted(fits);
        root.draw(&Text::new(text, (c.x as i32 + 6, c.y as i32 + 4), style.clone()))
            .map_err(|e| Error::BadInput(format!("drawing the gallery: {e}")))?;
    }
    root.present().map_err(|e| Error::BadInput(format!("drawing the gallery: {e}")))?;
    Ok(())
}

/// A model's label from its path: the first folder above it that is not a
/// checkpoint's (`checkpoints`, `step_N`), e.g. `data.n=16,seed=0` for
/// `runs/sweeps/x/data.n=16,seed=0/checkpoints/step_002000/model.onnx`.
pub fn default_label(path: &Path) -> String {
    let skip = |c: &str| {
        c == "checkpoints"
            || c.starts_with("step_")
            || c.ends_with(".onnx")
            || c == "."
            || c == ".."
    };
    path.components()
        .rev()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .find(|c| !skip(c))
        .unwrap_or_else(|| path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::Caption;

    #[test]
    fn a_caption_too_wide_for_its_cell_cuts_its_label_and_keeps_its_suffix() {
        let fits = |t: &str| t.chars().count() <= 16;
        assert_eq!(Caption::new(0, 0, "own", ": attempt 4").fitted(fits), "own: attempt 4");
        assert_eq!(
            Caption::new(0, 0, "tiny-attempts-synthetic", ": attempt 4").fitted(fits),
            "tiny…: attempt 4"
        );
        assert_eq!(Caption::new(0, 0, "seed=0", "").fitted(|_| false), "");
        assert_eq!(Caption::new(0, 0, "x", ": attempt 4").fitted(|_| false), "attempt 4");
    }
}
