//! Training behaviour: every parameter learns, each model part can overfit one
//! batch, a resumed run continues the same curve, and bad runs stop cleanly.

use std::sync::Arc;

use candle_core::{Device, Tensor};
use icrl_env::{Corpus, PoolSize, SequenceBuilder, Split, TaskSampler};
use icrl_trainer::model::IcrlModel;
use icrl_trainer::optim::AdamW;
use icrl_trainer::params::Params;
use icrl_trainer::train::{batch_tensors, build_model, train, TrainOptions};
use icrl_trainer::{Error, TrainConfig};
use rand::SeedableRng;

fn small_cfg(extra: &[&str]) -> TrainConfig {
    let mut ov: Vec<String> =
        ["data.batch_size=4", "eval.tasks=2", "eval.loss_sequences=2", "optim.warmup_steps=2"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    ov.extend(extra.iter().map(|s| s.to_string()));
    TrainConfig::default().with_overrides(&ov).unwrap()
}

fn batch(cfg: &TrainConfig, n: usize, seed: u64) -> icrl_env::Batch {
    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let s = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, env.augment.clone()).unwrap();
    SequenceBuilder::new(s, env, Default::default())
        .unwrap()
        .build(n, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed))
        .unwrap()
}

fn loss_and_grads(
    model: &IcrlModel,
    b: &icrl_env::Batch,
) -> (f32, candle_core::backprop::GradStore) {
    let (img, steps, tgt, mask) = batch_tensors(b, &Device::Cpu).unwrap();
    let dynamics = model
        .reads_dynamics()
        .then(|| icrl_trainer::batch_stream::dynamics_tensor(b, &Device::Cpu).unwrap());
    let loss = model.objective(&img, &steps, dynamics.as_ref(), &tgt, &mask, true).unwrap();
    (loss.to_scalar::<f32>().unwrap(), loss.backward().unwrap())
}

#[test]
fn every_parameter_learns_when_given_the_true_dynamics() {
    every_parameter_learns(small_cfg(&["model.dynamics_input=true"]));
    // Without the dynamics such a model refuses to run.
    let cfg = small_cfg(&["model.dynamics_input=true"]);
    let model = build_model(&cfg, &Params::new(1)).unwrap();
    let (img, steps, tgt, mask) = batch_tensors(&batch(&cfg, 2, 0), &Device::Cpu).unwrap();
    let err = model.objective(&img, &steps, None, &tgt, &mask, false).unwrap_err().to_string();
    assert!(err.contains("true dynamics"), "{err}");
}

#[test]
fn the_per_episode_losses_average_to_the_objective() {
    // Every episode has H masked steps, so the mean of the per-episode
    // losses is the objective over the whole sequence.
    let cfg = small_cfg(&[]);
    let model = build_model(&cfg, &Params::new(3)).unwrap();
    let (img, steps, tgt, mask) = batch_tensors(&batch(&cfg, 3, 1), &Device::Cpu).unwrap();
    let whole: f32 =
        model.objective(&img, &steps, None, &tgt, &mask, false).unwrap().to_scalar().unwrap();
    let by = model.objective_by_episode(&img, &steps, None, &tgt, &mask).unwrap();
    assert_eq!(by.len(), 2);
    let mean = by.iter().sum::<f64>() / 2.0;
    assert!(
        (mean - whole as f64).abs() < 1e-6 * whole.max(1e-3) as f64 * 10.0,
        "{by:?} vs {whole}"
    );
    assert_ne!(by[0], by[1]);
}

#[test]
fn every_parameter_receives_a_finite_nonzero_gradient() {
    every_parameter_learns(small_cfg(&[]));
}

#[test]
fn every_parameter_learns_with_spatial_image_tokens() {
    // The cell embeddings and the per-cell projection, with the true
    // dynamics added to every image token.
    every_parameter_learns(small_cfg(&[
        "encoder.spatial_tokens=true",
        "model.block_size=134",
        "model.dynamics_input=true",
    ]));
}

#[test]
fn every_parameter_learns_with_the_discrete_head() {
    every_parameter_learns(small_cfg(&["model.action_bins=64"]));
}

fn every_parameter_learns(cfg: TrainConfig) {
    let params = Params::new(1);
    let model = build_model(&cfg, &params).unwrap();
    let b = batch(&cfg, 4, 0);
    // One step first: zero-initialised residual branches hide the gradient of the
    // convolution before them at step 0, by design.
    let mut opt = AdamW::new(params.named(), cfg.optim.clone()).unwrap();
    let (_, g) = loss_and_grads(&model, &b);
    opt.step(&g, 1e-3, 1.0).unwrap();
    let (_, g) = loss_and_grads(&model, &b);
    for (name, v) in params.named() {
        let grad = g.get(v.as_tensor()).unwrap_or_else(|| panic!("{name} gets no gradient"));
        let s: f32 = grad.abs().unwrap().sum_all().unwrap().to_scalar().unwrap();
        assert!(s.is_finite() && s > 0.0, "{name}: |grad| sum {s}");
    }
    // A gradient is not learning: every parameter also moves in the next step.
    let before: Vec<Tensor> =
        params.named().iter().map(|(_, v)| v.as_tensor().copy().unwrap()).collect();
    opt.step(&g, 1e-3, 1.0).unwrap();
    for ((name, v), old) in params.named().iter().zip(&before) {
        let moved: f32 =
            (v.as_tensor() - old).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
        assert!(moved.is_finite() && moved > 0.0, "{name} did not change in a step: {moved}");
    }
}

#[test]
fn the_decoder_overfits_one_batch() {
    let (_, first, last) = overfits_one_batch(small_cfg(&[]), 150);
    assert!(last < first * 0.1, "loss {first} -> {last}");
}

#[test]
fn the_discrete_head_overfits_one_batch_and_its_actions_reach_the_targets() {
    let cfg = small_cfg(&["model.action_bins=16"]);
    let b = batch(&cfg, 4, 1);
    let (img, steps, tgt, mask) = batch_tensors(&b, &Device::Cpu).unwrap();
    let decoded_mse = |m: &IcrlModel| -> f32 {
        let pred = m.forward_sequences(&img, &steps, None, false).unwrap();
        IcrlModel::mse(&pred, &tgt, &mask).unwrap().to_scalar().unwrap()
    };
    let before = decoded_mse(&build_model(&cfg, &Params::new(2)).unwrap());
    let (model, first, last) = overfits_one_batch(cfg.clone(), 60);
    let after = decoded_mse(&model);
    assert!(last < first * 0.5, "cross-entropy {first} -> {last}");
    assert!(after < before * 0.5, "decoded-action MSE {before} -> {after}");
}

/// `steps` AdamW steps on one batch: the model and its first and last loss.
fn overfits_one_batch(cfg: TrainConfig, steps: usize) -> (IcrlModel, f32, f32) {
    let params = Params::new(2);
    let model = build_model(&cfg, &params).unwrap();
    let b = batch(&cfg, 4, 1);
    let mut opt = AdamW::new(params.named(), cfg.optim.clone()).unwrap();
    let (first, _) = loss_and_grads(&model, &b);
    let mut last = first;
    for _ in 0..steps {
        let (l, g) = loss_and_grads(&model, &b);
        opt.step(&g, 3e-3, 1.0).unwrap();
        last = l;
    }
    (model, first, last)
}

#[test]
fn the_image_encoder_overfits_and_keeps_where_the_ink_is() {
    // Regress each image's first stroke point: impossible if position were pooled away.
    let cfg = small_cfg(&[]);
    let params = Params::new(3);
    let model = build_model(&cfg, &params).unwrap();
    let b = batch(&cfg, 8, 2);
    let (n, s) = (b.batch * b.episodes, b.image_size);
    let images = Tensor::from_slice(&b.images, (n, 1, s, s), &Device::Cpu).unwrap();
    // Target: the canvas position of the first point = pen after step 1 (END-free: token o_2's pen).
    let targets: Vec<f32> =
        (0..n).flat_map(|e| b.steps[(e * 51 + 1) * 7 + 3..(e * 51 + 1) * 7 + 5].to_vec()).collect();
    let targets = Tensor::from_vec(targets, (n, 2), &Device::Cpu).unwrap();
    let enc_params: Vec<(String, candle_core::Var)> =
        params.named().into_iter().filter(|(k, _)| k.starts_with("enc.")).collect();
    let mut opt = AdamW::new(enc_params, cfg.optim.clone()).unwrap();
    let loss_of = |model: &IcrlModel| {
        let e = model.encode_images(&images, None).unwrap().narrow(1, 0, 2).unwrap();
        (e - &targets).unwrap().sqr().unwrap().mean_all().unwrap()
    };
    let first: f32 = loss_of(&model).to_scalar().unwrap();
    for _ in 0..200 {
        let l = loss_of(&model);
        let g = l.backward().unwrap();
        opt.step(&g, 3e-3, 1.0).unwrap();
    }
    let last: f32 = loss_of(&model).to_scalar().unwrap();
    assert!(last < first * 0.05 && last < 1e-3, "encoder loss {first} -> {last}");
}

#[test]
fn a_resumed_run_continues_the_same_curve() {
    let cfg = small_cfg(&["steps=6", "eval.every=3"]);
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let full = train(&cfg, a.path(), &TrainOptions::default()).unwrap();
    let first =
        train(&cfg, b.path(), &TrainOptions { stop_after: Some(3), ..Default::default() }).unwrap();
    assert_eq!(first.last.step, 3);
    let resumed =
        train(&cfg, b.path(), &TrainOptions { resume: true, ..Default::default() }).unwrap();
    assert_eq!(resumed.last.step, 6);
    let wa = candle_core::safetensors::load(
        a.path().join("checkpoints/step_000006/weights.safetensors"),
        &Device::Cpu,
    )
    .unwrap();
    let wb = candle_core::safetensors::load(
        b.path().join("checkpoints/step_000006/weights.safetensors"),
        &Device::Cpu,
    )
    .unwrap();
    for (k, ta) in &wa {
        let d: f32 = (ta - &wb[k]).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
        assert!(d < 1e-6, "{k} differs by {d} after resume");
    }
    assert_eq!(full.last.train_loss, resumed.last.train_loss);
    // Every checkpoint carries its backend-test data set and a verified ONNX file.
    let ck = a.path().join("checkpoints/step_000003");
    for f in
        ["model.onnx", "test_data_set_0/input_0.pb", "test_data_set_0/output_0.pb", "state.json"]
    {
        assert!(ck.join(f).exists(), "{f} missing");
    }
    assert!(a.path().join("curves.png").exists());

    // The finished run is not lost to a second run into its folder...
    let metrics = std::fs::read(b.path().join("metrics.jsonl")).unwrap();
    let err = train(&cfg, b.path(), &TrainOptions::default()).unwrap_err();
    assert!(matches!(err, Error::RunExists { .. }) && err.is_bad_input(), "{err}");
    assert!(err.to_string().contains("config.toml, metrics.jsonl, latest.json"), "{err}");
    assert_eq!(std::fs::read(b.path().join("metrics.jsonl")).unwrap(), metrics);
    // ...nor continued under other settings, which are listed...
    let other = small_cfg(&["steps=6", "eval.every=3", "seed=5", "optim.lr=0.01"]);
    let err =
        train(&other, b.path(), &TrainOptions { resume: true, ..Default::default() }).unwrap_err();
    assert!(matches!(err, Error::ResumeMismatch { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("seed: 0 in the run, 5 now") && msg.contains("optim.lr:"), "{msg}");
    assert_eq!(std::fs::read(b.path().join("metrics.jsonl")).unwrap(), metrics);
    // ...and replaced only when told: no checkpoint of the old run is left beside the new one.
    let short = small_cfg(&["steps=2", "eval.every=2"]);
    train(&short, b.path(), &TrainOptions { overwrite: true, ..Default::default() }).unwrap();
    let steps: Vec<String> = std::fs::read_dir(b.path().join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(steps, ["step_000002"], "{steps:?}");
}

#[test]
fn a_diverging_run_stops_and_keeps_the_last_good_checkpoint() {
    let cfg = small_cfg(&[
        "steps=40",
        "eval.every=1",
        "optim.lr=1e6",
        "optim.min_lr=1e6",
        "optim.grad_clip=0.0",
    ]);
    let dir = tempfile::tempdir().unwrap();
    let err = train(&cfg, dir.path(), &TrainOptions::default()).unwrap_err();
    // The steps that ended with finite parameters: each was checkpointed (eval.every = 1).
    let good = match &err {
        Error::NonFinite { step, .. } => *step,
        Error::NonFiniteParameter { step, .. } => step - 1,
        other => panic!("not a divergence error: {other}"),
    };
    assert!(err.to_string().contains("last good"), "{err}");
    assert!(good >= 1, "the run must diverge after a good step for this test to test: {err}");
    let latest = icrl_trainer::train::latest_checkpoint(dir.path()).unwrap().expect("latest.json");
    assert_eq!(latest.step, good, "the last good checkpoint is the one kept: {err}");
    let w = candle_core::safetensors::load(latest.dir.join("weights.safetensors"), &Device::Cpu)
        .unwrap();
    assert!(!w.is_empty());
    for (k, t) in w {
        let s: f32 = t.abs().unwrap().sum_all().unwrap().to_scalar().unwrap();
        assert!(s.is_finite(), "the kept checkpoint has a non-finite {k}");
    }
    let onnx = std::fs::read(latest.dir.join("model.onnx")).unwrap();
    assert!(matches!(
        icrl_model_file::integrity::verify(&onnx),
        Ok(icrl_model_file::integrity::Integrity::Verified { .. })
    ));
    // No checkpoint of the diverged step, and one metrics record per good step.
    assert!(!dir.path().join(format!("checkpoints/step_{:06}", good + 1)).exists());
    let records = icrl_trainer::plot::read_records(&dir.path().join("metrics.jsonl")).unwrap();
    assert_eq!(records.len(), good, "{records:?}");
}

#[test]
fn an_unwritable_output_folder_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let err = train(&small_cfg(&["steps=1"]), &file.join("out"), &TrainOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("a_file"), "{err}");
}

#[test]
fn the_pretext_stage_learns_to_locate_stroke_points() {
    let cfg = small_cfg(&[
        "pretext.steps=150",
        "pretext.batch_size=32",
        "pretext.eval_images=64",
        "pretext.lr=3e-3",
    ]);
    let params = Params::new(cfg.seed);
    let model = build_model(&cfg, &params).unwrap();
    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let builder = |split| {
        icrl_env::PretextBuilder::new(
            TaskSampler::new(corpus.clone(), split, PoolSize::All, 0, env.augment.clone()).unwrap(),
            env.clone(),
        )
        .unwrap()
    };
    let enc = params.named().into_iter().filter(|(n, _)| n.starts_with("enc.")).collect();
    let (r, sample) = icrl_trainer::pretext_stage::run(
        &cfg,
        model.encoder(),
        enc,
        &builder(Split::Train),
        &builder(Split::Test),
        false,
    )
    .unwrap();
    assert!(r.last_loss < 0.5 * r.first_loss, "point loss {} -> {}", r.first_loss, r.last_loss);
    assert!(
        r.test_distance_after < r.test_distance_before,
        "held-out distance {} -> {}",
        r.test_distance_before,
        r.test_distance_after
    );
    assert!(
        r.test_distance_after < r.test_distance_mean_baseline,
        "held-out {} vs mean baseline {}",
        r.test_distance_after,
        r.test_distance_mean_baseline
    );
    assert_eq!(sample.predicted.len(), 64 * 50 * icrl_env::POINT_DIM);
}

#[test]
fn a_frozen_pretrained_encoder_stays_fixed_and_its_head_is_not_exported() {
    let cfg = small_cfg(&[
        "steps=2",
        "eval.every=1",
        "pretext.steps=3",
        "pretext.batch_size=4",
        "pretext.eval_images=4",
        "pretext.freeze_encoder=true",
    ]);
    let dir = tempfile::tempdir().unwrap();
    train(&cfg, dir.path(), &TrainOptions::default()).unwrap();
    let report: icrl_trainer::pretext_stage::PretextReport =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("pretext.json")).unwrap())
            .unwrap();
    assert_eq!(report.steps, 3);
    assert!(report.test_distance_after.is_finite() && dir.path().join("pretext.png").exists());
    let load = |s: usize| {
        candle_core::safetensors::load(
            dir.path().join(format!("checkpoints/step_{s:06}/weights.safetensors")),
            &Device::Cpu,
        )
        .unwrap()
    };
    let (w1, w2) = (load(1), load(2));
    let init = Params::new(cfg.seed);
    build_model(&cfg, &init).unwrap();
    let init = init.tensors();
    let diff = |a: &Tensor, b: &Tensor| -> f32 {
        (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap()
    };
    assert!(
        w1.keys().all(|k| !k.starts_with("pretext")),
        "the pretext head leaked into the checkpoint"
    );
    let mut moved_by_pretext = 0;
    for (k, t1) in &w1 {
        let d12 = diff(t1, &w2[k]);
        if k.starts_with("enc.") {
            assert_eq!(d12, 0.0, "{k} moved while frozen");
            moved_by_pretext += (diff(t1, &init[k]) > 0.0) as usize;
        } else if k.ends_with(".weight") && !k.starts_with("ln") && !k.contains(".ln_") {
            assert!(d12 > 0.0, "{k} did not train");
        }
    }
    assert!(moved_by_pretext > 0, "the pretext stage changed no encoder weight");
    // A frozen encoder is out of the backward pass altogether.
    let params = Params::new(cfg.seed);
    let model = build_model(&cfg, &params).unwrap();
    model.encoder().freeze();
    let (_, grads) = loss_and_grads(&model, &batch(&cfg, 2, 0));
    for (k, v) in params.named() {
        assert_eq!(
            grads.get(v.as_tensor()).is_some(),
            !k.starts_with("enc."),
            "{k}: gradient presence"
        );
    }
}

#[test]
fn the_cli_refuses_to_overwrite_or_misresume_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out = out.to_str().unwrap();
    let small = [
        "--set",
        "data.batch_size=4",
        "--set",
        "eval.tasks=2",
        "--set",
        "eval.loss_sequences=2",
        "--set",
        "optim.warmup_steps=1",
        "--set",
        "eval.every=2",
        "--steps",
        "2",
        "--quiet",
    ];
    let train = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_icrl-train"))
            .args(args)
            .output()
            .unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let fresh: Vec<&str> = ["--out", out].iter().chain(small.iter()).copied().collect();
    let (code, err) = train(&fresh);
    assert_eq!(code, Some(0), "{err}");
    let config = std::fs::read(dir.path().join("run/config.toml")).unwrap();
    let (code, err) = train(&fresh);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("already holds a run") && err.contains("--force"), "{err}");
    assert_eq!(std::fs::read(dir.path().join("run/config.toml")).unwrap(), config);
    let (code, err) = train(&["--resume", out, "--out", out]);
    assert_eq!(code, Some(2), "--resume reads the run's own folder and config: {err}");
    let (code, err) = train(&["--resume", out, "--set", "seed=3", "--quiet"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("seed: 0 in the run, 3 now"), "{err}");
    // Another thread count is no other run: this one is only finished already.
    let (code, err) = train(&["--resume", out, "--set", "threads=1", "--quiet"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("already at step 2") && !err.contains("other settings"), "{err}");
    let forced: Vec<&str> = fresh.iter().copied().chain(["--force"]).collect();
    let (code, err) = train(&forced);
    assert_eq!(code, Some(0), "{err}");
}

#[test]
fn a_run_logged_to_a_pipe_prints_plain_progress_lines() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, quiet: bool| {
        let out = dir.path().join(name);
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_icrl-train"));
        cmd.args(["--out", out.to_str().unwrap(), "--steps", "3"]);
        for set in ["data.batch_size=4", "eval.tasks=2", "eval.loss_sequences=2", "eval.every=3"] {
            cmd.args(["--set", set]);
        }
        if quiet {
            cmd.arg("--quiet");
        }
        let o = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{err}");
        err
    };
    // stderr is a pipe here, as in a Slurm log: no bar is drawn, lines are.
    let err = run("logged", false);
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("steps/s")).collect();
    assert!(lines.first().is_some_and(|l| l.starts_with("step 1/3  loss ")), "{err}");
    assert!(lines.last().is_some_and(|l| l.starts_with("step 3/3  loss ")), "{err}");
    assert!(lines.iter().all(|l| l.contains(" left") && l.contains(" lr ")), "{err}");
    assert!(err.contains("step 3: closed loop train"), "the evaluation is logged too: {err}");
    assert!(!run("quiet", true).contains("steps/s"), "--quiet prints no progress");
}

#[test]
fn a_run_folder_another_process_is_writing_is_refused_before_anything_is_written() {
    let cfg = small_cfg(&["steps=2", "eval.every=2", "eval.tasks=2"]);
    let dir = tempfile::tempdir().unwrap();
    // Another trainer holds the folder (here: this process, through the same lock).
    let held = icrl_trainer::run_folder::lock(dir.path()).unwrap();
    for resume in [false, true] {
        let err =
            train(&cfg, dir.path(), &TrainOptions { resume, ..Default::default() }).unwrap_err();
        assert!(matches!(err, icrl_trainer::Error::RunBusy { .. }), "{err}");
        assert!(err.is_bad_input());
        assert!(err.to_string().contains(&format!("pid {}", std::process::id())), "{err}");
    }
    assert!(icrl_trainer::run_folder::run_files_in(dir.path()).is_empty(), "nothing written");
    drop(held);
    train(&cfg, dir.path(), &TrainOptions::default()).unwrap();
}

#[test]
fn a_cut_last_line_of_the_metrics_is_dropped_on_resume() {
    let cfg = small_cfg(&["steps=4", "eval.every=2", "eval.tasks=2"]);
    let dir = tempfile::tempdir().unwrap();
    train(&cfg, dir.path(), &TrainOptions { stop_after: Some(2), ..Default::default() }).unwrap();
    // A crash or a full disk in the middle of a record.
    let metrics = dir.path().join("metrics.jsonl");
    let mut text = std::fs::read_to_string(&metrics).unwrap();
    text.push_str("{\"step\":3,\"train_zero");
    std::fs::write(&metrics, &text).unwrap();
    train(&cfg, dir.path(), &TrainOptions { resume: true, ..Default::default() }).unwrap();
    let text = std::fs::read_to_string(&metrics).unwrap();
    let steps: Vec<u64> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("every line a whole record"))
        .filter_map(|v| v["step"].as_u64())
        .collect();
    assert_eq!(steps, [2, 4], "{text}");
}

#[test]
fn a_damaged_checkpoint_is_refused_on_resume_naming_its_file() {
    let cfg = small_cfg(&["steps=4", "eval.every=2", "eval.tasks=2"]);
    let dir = tempfile::tempdir().unwrap();
    train(&cfg, dir.path(), &TrainOptions { stop_after: Some(2), ..Default::default() }).unwrap();
    let ckpt = dir.path().join("checkpoints/step_000002");
    assert!(ckpt.join("digests.json").exists());
    let resume = || train(&cfg, dir.path(), &TrainOptions { resume: true, ..Default::default() });
    let damage = |name: &str, f: &dyn Fn(&mut Vec<u8>)| {
        let path = ckpt.join(name);
        let good = std::fs::read(&path).unwrap();
        let mut bad = good.clone();
        f(&mut bad);
        std::fs::write(&path, &bad).unwrap();
        let e = resume().unwrap_err().to_string();
        assert!(e.contains(name) && e.contains("damaged"), "{name}: {e}");
        std::fs::write(&path, &good).unwrap();
    };
    // One bit of one weight; a cut optimizer state; the step edited.
    damage("weights.safetensors", &|b| {
        let at = b.len() - 5;
        b[at] ^= 1;
    });
    damage("optimizer.safetensors", &|b| b.truncate(b.len() / 2));
    damage("state.json", &|b| {
        *b = String::from_utf8(b.clone())
            .unwrap()
            .replace("\"step\": 2", "\"step\": 25")
            .into_bytes()
    });
    // Undamaged, it resumes; without digests (an older checkpoint) too.
    std::fs::remove_file(ckpt.join("digests.json")).unwrap();
    resume().unwrap();
}

#[test]
fn a_start_that_cannot_read_its_data_leaves_no_run_behind() {
    let mut cfg = small_cfg(&["steps=2", "eval.every=2", "eval.tasks=2"]);
    cfg.data.corpus.source = icrl_env::SourceKind::Omniglot;
    cfg.data.corpus.omniglot_dir = Some("/etc".into());
    let dir = tempfile::tempdir().unwrap();
    let err = train(&cfg, dir.path(), &TrainOptions::default()).unwrap_err();
    assert!(err.is_bad_input(), "{err}");
    assert!(icrl_trainer::run_folder::run_files_in(dir.path()).is_empty(), "no config.toml left");
    // An output "folder" that is a file is bad input too (exit 2), and stays as it was.
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"mine").unwrap();
    let err = train(&small_cfg(&["steps=2"]), &file, &TrainOptions::default()).unwrap_err();
    assert!(err.is_bad_input() && err.to_string().contains("is a file"), "{err}");
    assert_eq!(std::fs::read(&file).unwrap(), b"mine");
}
