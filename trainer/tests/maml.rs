//! The MAML baseline: its exported adaptation step matches candle's autograd,
//! meta-training lowers the meta-loss, every parameter learns, and a run
//! checkpoints and resumes like an ICRL run.

use std::sync::Arc;

use candle_core::Device;
use icrl_env::{Corpus, PoolSize, SequenceBuilder, SequenceConfig, Split, TaskSampler};
use icrl_trainer::learner::Learner;
use icrl_trainer::maml::{MamlModel, MetaBatch};
use icrl_trainer::optim::AdamW;
use icrl_trainer::params::Params;
use icrl_trainer::train::{train, TrainOptions};
use icrl_trainer::TrainConfig;
use rand::SeedableRng;

fn maml_cfg(extra: &[&str]) -> TrainConfig {
    let preset = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maml-tiny.toml");
    let mut ov: Vec<String> = [
        "data.batch_size=4",
        "eval.tasks=2",
        "eval.loss_sequences=2",
        "optim.warmup_steps=2",
        "maml.hidden=[32, 32]",
        "maml.eval_adapt_steps=2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    ov.extend(extra.iter().map(|s| s.to_string()));
    TrainConfig::read(&preset).unwrap().with_overrides(&ov).unwrap()
}

fn batch(cfg: &TrainConfig, n: usize, seed: u64) -> icrl_env::Batch {
    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let s = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, env.augment.clone()).unwrap();
    let seq = SequenceConfig { episodes: cfg.data.sequence.episodes, ..Default::default() };
    SequenceBuilder::new(s, env, seq)
        .unwrap()
        .build(n, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed))
        .unwrap()
}

#[test]
fn the_exported_adaptation_step_matches_candle_autograd() {
    // After a few meta-steps (so the weights are not at their initial values),
    // the file's encoder, policy, starting point and adaptation step agree with
    // candle (adapted weights from `backward`) in tract and candle-onnx.
    let cfg = maml_cfg(&["maml.hidden=[48, 40, 32]"]);
    let params = Params::new(4);
    let learner = Learner::build(&cfg, &params).unwrap();
    let mut opt = AdamW::new(params.named(), cfg.optim.clone()).unwrap();
    let b = batch(&cfg, 4, 0);
    for _ in 0..3 {
        let g = learner.loss(&b, true).unwrap().backward().unwrap();
        opt.step(&g, 1e-3, 1.0).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let onnx = learner.export_verified(&params, &cfg, 3, dir.path()).unwrap();
    assert!(onnx.exists() && dir.path().join("test_data_set_0/output_0.pb").exists());
    // The check is not vacuous: a wrong inner learning rate is caught.
    let Learner::Maml(m) = &learner else { panic!("a MAML config builds a MAML learner") };
    let (mut inputs, outputs) = icrl_trainer::maml::export::reference_io(m, &cfg).unwrap();
    let lr = inputs.iter_mut().find(|(n, _, _)| n == "inner_lr").unwrap();
    lr.2[0] *= 1.5;
    let err = icrl_trainer::export::verify::verify_export(&onnx, &inputs, &outputs, 1e-4)
        .unwrap_err()
        .to_string();
    assert!(err.contains("adapted."), "{err}");
}

#[test]
fn meta_training_lowers_the_meta_loss_and_every_parameter_learns() {
    let cfg = maml_cfg(&[]);
    let params = Params::new(5);
    let learner = Learner::build(&cfg, &params).unwrap();
    let mut opt = AdamW::new(params.named(), cfg.optim.clone()).unwrap();
    let b = batch(&cfg, 8, 1);
    let first: f32 = learner.loss(&b, true).unwrap().to_scalar().unwrap();
    let mut last = first;
    let mut trace = Vec::new();
    for step in 0..80 {
        let loss = learner.loss(&b, true).unwrap();
        last = loss.to_scalar().unwrap();
        trace.push(last);
        let g = loss.backward().unwrap();
        if step == 1 {
            for (name, v) in params.named() {
                let grad =
                    g.get(v.as_tensor()).unwrap_or_else(|| panic!("{name} gets no gradient"));
                let s: f32 = grad.abs().unwrap().sum_all().unwrap().to_scalar().unwrap();
                assert!(s.is_finite() && s > 0.0, "{name}: |grad| sum {s}");
            }
        }
        let before: Vec<candle_core::Tensor> = if step == 1 {
            params.named().iter().map(|(_, v)| v.as_tensor().copy().unwrap()).collect()
        } else {
            Vec::new()
        };
        // As the trainer does: clip the global norm to 1 (second-order
        // meta-gradients through three inner steps can be large).
        let grads: Vec<Option<candle_core::Tensor>> =
            params.named().iter().map(|(_, v)| g.get(v.as_tensor()).cloned()).collect();
        let norm = icrl_trainer::optim::global_norm(&grads).unwrap();
        opt.step_with(&grads, 2e-3, if norm > 1.0 { 1.0 / norm } else { 1.0 }).unwrap();
        // A gradient is not learning: every parameter also moves in the step.
        for ((name, v), old) in params.named().iter().zip(&before) {
            let moved: f32 = (v.as_tensor() - old)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar()
                .unwrap();
            assert!(moved.is_finite() && moved > 0.0, "{name} did not change in a step: {moved}");
        }
    }
    assert!(last < first * 0.3, "meta-loss {first} -> {last}: {trace:?}");
    // The adaptation itself helps: one inner step lowers the support loss.
    let Learner::Maml(m) = &learner else { panic!() };
    let mb = MetaBatch::new(&b, &Device::Cpu).unwrap();
    assert_eq!(mb.history.dims(), &[8, 2, 50, icrl_env::HISTORY_DIM]);
    let lr: f32 = m.inner_lr().unwrap().to_scalar().unwrap();
    assert!(lr.is_finite() && lr > 0.0);
    let (n, k, h, _) = mb.history.dims4().unwrap();
    let e = m.encoder.forward(&mb.images).unwrap().reshape((n, k, m.config().embed_dim)).unwrap();
    let x_all = MamlModel::inputs(&e, &mb.history).unwrap();
    let x = x_all.narrow(1, 0, k - 1).unwrap();
    let d = x.dim(3).unwrap();
    let xs = x.reshape((n, (k - 1) * h, d)).unwrap();
    let ys = mb
        .executed
        .narrow(1, 0, k - 1)
        .unwrap()
        .reshape((n, (k - 1) * h, icrl_env::ACTION_DIM))
        .unwrap();
    let w0 = m.task_weights(n).unwrap();
    let (_, adapted) =
        icrl_trainer::maml::mlp::inner_step(&w0, &xs, &ys, &m.inner_lr().unwrap(), true).unwrap();
    let per_task = |w: &[candle_core::Tensor]| -> Vec<f32> {
        icrl_trainer::maml::mlp::mse(&icrl_trainer::maml::mlp::forward(w, &xs).unwrap().out, &ys)
            .unwrap()
            .to_vec1()
            .unwrap()
    };
    let (before, after) = (per_task(&w0), per_task(&adapted));
    let lowered = before.iter().zip(&after).filter(|(b, a)| a < b).count();
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    assert!(
        mean(&after) < mean(&before),
        "one inner step: support loss {} -> {}",
        mean(&before),
        mean(&after)
    );
    assert!(lowered * 4 >= 3 * n, "the step lowers the support loss of most tasks: {lowered} of {n} ({before:?} -> {after:?})");
    // What meta-training is for: the step adapted on the support episodes
    // also lowers the loss on each task's held-out query episode (the last).
    let xq = x_all.narrow(1, k - 1, 1).unwrap().reshape((n, h, d)).unwrap();
    let yq =
        mb.executed.narrow(1, k - 1, 1).unwrap().reshape((n, h, icrl_env::ACTION_DIM)).unwrap();
    let query = |w: &[candle_core::Tensor]| -> Vec<f32> {
        icrl_trainer::maml::mlp::mse(&icrl_trainer::maml::mlp::forward(w, &xq).unwrap().out, &yq)
            .unwrap()
            .to_vec1()
            .unwrap()
    };
    let (qb, qa) = (query(&w0), query(&adapted));
    assert!(
        mean(&qa) < mean(&qb),
        "one inner step on the support: held-out query loss {} -> {} ({qb:?} -> {qa:?})",
        mean(&qb),
        mean(&qa)
    );
}

#[test]
fn a_maml_run_checkpoints_and_resumes() {
    let cfg = maml_cfg(&["steps=4", "eval.every=2"]);
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let full = train(&cfg, a.path(), &TrainOptions::default()).unwrap();
    train(&cfg, b.path(), &TrainOptions { stop_after: Some(2), ..Default::default() }).unwrap();
    let resumed =
        train(&cfg, b.path(), &TrainOptions { resume: true, ..Default::default() }).unwrap();
    assert_eq!(full.last.train_loss, resumed.last.train_loss);
    assert!(full.last.test_one_shot.is_finite() && full.last.test_zero_shot.is_finite());
    let meta = std::fs::read(a.path().join("checkpoints/step_000004/model.onnx")).unwrap();
    assert!(String::from_utf8_lossy(&meta).contains("maml-policy"));
    // An ICRL config cannot resume a MAML run.
    let icrl = TrainConfig { kind: icrl_trainer::config::ModelKind::Icrl, ..cfg.clone() };
    let err = train(
        &TrainConfig { steps: 6, ..icrl },
        b.path(),
        &TrainOptions { resume: true, ..Default::default() },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("kind: \"maml\" in the run, \"icrl\" now"), "{err}");
}
