//! The pretext stage: the image encoder learns to locate a goal image's
//! stroke points before the policy trains on it (`[pretext]` in the config,
//! off by default).
//!
//! A linear head over the encoder's embedding predicts the `H` points
//! `(x, y, lift)` of the drawing (`icrl_env::pretraining::pretext`), trained with MSE by
//! AdamW on the policy's own training pool. The head lives in a parameter
//! store of its own, so nothing of it reaches the policy's checkpoints or its
//! ONNX export; the encoder's weights are what the stage leaves behind.
//!
//! [`run`] returns a [`PretextReport`]: the loss curve's ends and, on held-out
//! images, the mean canvas distance of the predicted points to the true ones
//! next to the distance of the per-step mean of the training points (the
//! "mean" baseline of DESIGN section 3, for points).

use std::time::Instant;

use candle_core::{Device, Module, Tensor, Var};
use candle_nn::Init;
use icrl_env::{PretextBatch, PretextBuilder, POINT_DIM};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{OptimConfig, TrainConfig};
use crate::encoder::ImageEncoder;
use crate::error::{Error, Result};
use crate::ops::Linear;
use crate::optim::{global_norm, lr_at, AdamW};
use crate::params::Params;

/// What the pretext stage measured (written to `pretext.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretextReport {
    /// Optimiser steps taken.
    pub steps: usize,
    /// Wall time of the stage.
    pub seconds: f64,
    /// Mean training loss over the first tenth of the steps.
    pub first_loss: f64,
    /// Mean training loss over the last tenth of the steps.
    pub last_loss: f64,
    /// Held-out images: mean canvas distance of predicted to true points, before the stage.
    pub test_distance_before: f64,
    /// The same after the stage.
    pub test_distance_after: f64,
    /// The same for the per-step mean of the training points (a constant guess).
    pub test_distance_mean_baseline: f64,
    /// Held-out images: fraction of lifts predicted on the right side of 0.5, after the stage.
    pub test_lift_accuracy: f64,
}

/// Predicted points of held-out images, for the picture.
pub struct PretextSample {
    /// The held-out batch.
    pub batch: PretextBatch,
    /// Predicted `(B, H, POINT_DIM)`.
    pub predicted: Vec<f32>,
}

/// The encoder with the stage's linear head.
struct PointHead<'a> {
    encoder: &'a ImageEncoder,
    head: Linear,
    horizon: usize,
}

impl PointHead<'_> {
    /// # Shapes
    /// images `(B, S, S)` -> points `(B, H, POINT_DIM)`
    fn forward(&self, b: &PretextBatch) -> Result<Tensor> {
        let s = b.image_size;
        let img = Tensor::from_slice(&b.images, (b.batch, 1, s, s), self.encoder.device())?;
        let e = self.encoder.forward(&img)?.flatten_from(1)?; // (B, C) or, with spatial tokens, (B, P C)
        Ok(self.head.forward(&e)?.reshape((b.batch, self.horizon, POINT_DIM))?)
    }
}

fn targets(b: &PretextBatch, dev: &Device) -> Result<Tensor> {
    Ok(Tensor::from_slice(&b.points, (b.batch, b.horizon, POINT_DIM), dev)?)
}

/// Mean canvas distance between predicted and true points, and the share of
/// lifts on the right side of 0.5.
pub fn point_errors(predicted: &[f32], truth: &[f32]) -> (f64, f64) {
    let (mut d, mut right, mut n) = (0f64, 0usize, 0usize);
    for (p, t) in predicted.chunks(POINT_DIM).zip(truth.chunks(POINT_DIM)) {
        d += (((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2)) as f64).sqrt();
        right += ((p[2] >= 0.5) == (t[2] >= 0.5)) as usize;
        n += 1;
    }
    (d / n.max(1) as f64, right as f64 / n.max(1) as f64)
}

/// The per-step mean of a batch's points, repeated for `batch` samples.
fn mean_points(b: &PretextBatch, batch: usize) -> Vec<f32> {
    let per = b.horizon * POINT_DIM;
    let mut mean = vec![0f32; per];
    for i in 0..b.batch {
        mean.iter_mut().zip(b.points_of(i)).for_each(|(m, v)| *m += v / b.batch as f32);
    }
    mean.repeat(batch)
}

/// Runs the stage on `encoder` (whose parameters are `encoder_vars`), drawing
/// training images from `train` and the report's held-out images from `test`.
pub fn run(
    cfg: &TrainConfig,
    encoder: &ImageEncoder,
    encoder_vars: Vec<(String, Var)>,
    train: &PretextBuilder,
    test: &PretextBuilder,
    progress: bool,
) -> Result<(PretextReport, PretextSample)> {
    let p = &cfg.pretext;
    let h = cfg.env().horizon;
    let width = encoder.out_dim() * encoder.tokens();
    let head_params = Params::new(icrl_env::world::seed::PRETEXT_HEAD.of(cfg.seed));
    let vb = head_params.var_builder(encoder.device()).pp("pretext.head");
    let weight = vb.get_with_hints(
        (h * POINT_DIM, width),
        "weight",
        Init::Randn { mean: 0.0, stdev: 0.02 },
    )?;
    let bias = vb.get_with_hints(h * POINT_DIM, "bias", Init::Const(0.0))?;
    let model = PointHead { encoder, head: Linear::new(weight, Some(bias)), horizon: h };

    let mut vars = encoder_vars;
    vars.extend(head_params.named());
    let ocfg = OptimConfig {
        lr: p.lr,
        min_lr: p.lr / 10.0,
        warmup_steps: p.steps / 10,
        weight_decay: cfg.optim.weight_decay,
        ..OptimConfig::default()
    };
    let mut opt = AdamW::new(vars.clone(), ocfg.clone())?;

    let mut rng = ChaCha8Rng::seed_from_u64(icrl_env::world::seed::PRETEXT_DATA.of(cfg.seed));
    let held_out = test.build(p.eval_images, &mut ChaCha8Rng::seed_from_u64(cfg.eval.seed + 3))?;
    let reference =
        train.build(p.eval_images, &mut ChaCha8Rng::seed_from_u64(cfg.eval.seed + 4))?;
    let evaluate = |m: &PointHead| -> Result<(f64, f64, Vec<f32>)> {
        let pred = m.forward(&held_out)?.flatten_all()?.to_vec1::<f32>()?;
        let (d, lift) = point_errors(&pred, &held_out.points);
        Ok((d, lift, pred))
    };
    let (before, _, _) = evaluate(&model)?;

    let mut bar = crate::progress::StepProgress::new(progress, p.steps, "pretext ");
    let t0 = Instant::now();
    let tenth = (p.steps / 10).max(1);
    let (mut first, mut last) = ((0f64, 0usize), (0f64, 0usize));
    for step in 0..p.steps {
        let b = train.build(p.batch_size, &mut rng)?;
        let loss = (model.forward(&b)? - targets(&b, encoder.device())?)?.sqr()?.mean_all()?;
        let lv = loss.to_scalar::<f32>()?;
        if !lv.is_finite() {
            return Err(Error::NonFinite { step, loss: lv });
        }
        let store = loss.backward()?;
        let grads: Vec<Option<Tensor>> =
            vars.iter().map(|(_, v)| store.get(v.as_tensor()).cloned()).collect();
        let norm = global_norm(&grads)?;
        let clip = crate::optim::clip_factor(norm, ocfg.grad_clip);
        opt.step_with(&grads, lr_at(&ocfg, step, p.steps), clip)?;
        if step < tenth {
            first = (first.0 + lv as f64, first.1 + 1);
        }
        if step + tenth >= p.steps {
            last = (last.0 + lv as f64, last.1 + 1);
        }
        bar.step(format!("point loss {lv:.5}"));
    }
    bar.finish();
    let (after, lift, predicted) = evaluate(&model)?;
    let (baseline, _) = point_errors(&mean_points(&reference, held_out.batch), &held_out.points);
    let mean = |(s, n): (f64, usize)| if n == 0 { f64::NAN } else { s / n as f64 };
    let report = PretextReport {
        steps: p.steps,
        seconds: t0.elapsed().as_secs_f64(),
        first_loss: mean(first),
        last_loss: mean(last),
        test_distance_before: before,
        test_distance_after: after,
        test_distance_mean_baseline: baseline,
        test_lift_accuracy: lift,
    };
    Ok((report, PretextSample { batch: held_out, predicted }))
}

/// A picture of held-out goal images: for each of the first `n`, the true
/// points, then the predicted ones (strokes coloured in drawing order).
pub fn picture(sample: &PretextSample, n: usize) -> image::RgbImage {
    let b = &sample.batch;
    let per = b.horizon * POINT_DIM;
    let trajectory = |pts: &[f32]| -> (Vec<icrl_env::Point>, Vec<bool>) {
        pts.chunks(POINT_DIM).map(|p| ([p[0], p[1]], p[2] >= 0.5)).unzip()
    };
    let mut panels = Vec::new();
    for i in 0..n.min(b.batch) {
        let goal = icrl_env::GoalImage { size: b.image_size, pixels: b.image_of(i).to_vec() };
        for pts in [b.points_of(i), &sample.predicted[i * per..(i + 1) * per]] {
            let (points, lifts) = trajectory(pts);
            panels.push(icrl_env::shared::picture::panel(&goal, 160, Some((&points, &lifts))));
        }
    }
    icrl_env::shared::picture::side_by_side(&panels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_errors_measure_distance_and_lift_agreement() {
        let truth = [0.0, 0.0, 1.0, 1.0, 1.0, 0.0];
        let pred = [0.3, 0.4, 0.9, 1.0, 1.0, 0.7];
        let (d, lift) = point_errors(&pred, &truth);
        assert!((d - 0.25).abs() < 1e-6, "{d}");
        assert_eq!(lift, 0.5);
    }
}
