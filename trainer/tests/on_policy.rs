//! On-policy trials (`data.sequence.trial_policy = "model"`): the trial the
//! trainer writes is the model's own closed loop, its targets the expert's,
//! and a run trains on it.

use std::sync::Arc;

use candle_core::Device;
use icrl_env::{
    Corpus, PoolSize, SequenceBuilder, Split, StrokeEnv, TaskSampler, ACTION_DIM, OBS_DIM,
};
use icrl_trainer::on_policy::{play_attempts, play_trials};
use icrl_trainer::params::Params;
use icrl_trainer::train::{batch_tensors, build_model, train, TrainOptions};
use icrl_trainer::TrainConfig;
use rand::SeedableRng;

fn cfg(extra: &[&str]) -> TrainConfig {
    let mut ov: Vec<String> = [
        "data.batch_size=4",
        "eval.tasks=2",
        "eval.loss_sequences=2",
        "optim.warmup_steps=2",
        "data.sequence.pairing=\"transfer\"",
        "data.sequence.trial_policy=\"model\"",
        "data.sequence.model_trial_share=0.5",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    ov.extend(extra.iter().map(|s| s.to_string()));
    TrainConfig::default().with_overrides(&ov).unwrap()
}

fn builder(cfg: &TrainConfig) -> SequenceBuilder {
    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let s = TaskSampler::new(corpus, Split::Train, PoolSize::All, 0, env.augment.clone()).unwrap();
    SequenceBuilder::new(s, env, cfg.data.sequence.clone()).unwrap()
}

#[test]
fn the_played_trial_is_the_models_own_closed_loop_with_the_experts_targets() {
    for extra in [&[][..], &["encoder.spatial_tokens=true", "model.block_size=134"][..]] {
        let cfg = cfg(extra);
        let model = build_model(&cfg, &Params::new(5)).unwrap();
        let b = builder(&cfg);
        let original = b.build(4, &mut rand_chacha::ChaCha8Rng::seed_from_u64(2)).unwrap();
        let mut played = original.clone();
        play_trials(&model, &b, &mut played, cfg.data.sequence.model_trial_share).unwrap();
        let (k, h) = (played.episodes, played.horizon);
        // Fed its own trial, teacher forcing reproduces every action the model
        // played: the tokens are its closed loop, not the expert's.
        let (img, steps, _, _) = batch_tensors(&played, &Device::Cpu).unwrap();
        let pred: Vec<f32> = model
            .forward_sequences(&img, &steps, None, false)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let mut worst = 0f32;
        for seq in 0..2 {
            let ep = seq * k + k - 1;
            let expert = StrokeEnv::new(played.trial(seq).task.clone(), cfg.env().clone())
                .unwrap()
                .expert_actions()
                .to_vec();
            for t in 0..h {
                let executed = &played.steps[(ep * (h + 1) + t + 1) * OBS_DIM..][..ACTION_DIM];
                let predicted = &pred[(ep * h + t) * ACTION_DIM..][..ACTION_DIM];
                worst = worst.max(worst_gap(executed, predicted));
                assert_eq!(
                    played.targets[(ep * h + t) * ACTION_DIM..][..ACTION_DIM],
                    expert[t].to_array(),
                    "the target is the expert's point"
                );
            }
            assert_ne!(
                played.steps[ep * (h + 1) * OBS_DIM..(ep + 1) * (h + 1) * OBS_DIM],
                original.steps[ep * (h + 1) * OBS_DIM..(ep + 1) * (h + 1) * OBS_DIM]
            );
        }
        assert!(
            worst < 1e-4,
            "{extra:?}: teacher forcing and the played closed loop differ by {worst}"
        );
        // The other half of the batch, and every demonstration, keep the builder's.
        let per_seq = k * (h + 1) * OBS_DIM;
        assert_eq!(played.steps[2 * per_seq..], original.steps[2 * per_seq..]);
        assert_eq!(
            played.steps[..(k - 1) * (h + 1) * OBS_DIM],
            original.steps[..(k - 1) * (h + 1) * OBS_DIM]
        );
    }
}

#[test]
fn a_run_trains_on_its_own_trials_and_maml_refuses_them() {
    let cfg = cfg(&["steps=4", "eval.every=2", "data.sequence.model_trial_share=1.0"]);
    let dir = tempfile::tempdir().unwrap();
    let summary = train(&cfg, dir.path(), &TrainOptions::default()).unwrap();
    assert_eq!(summary.last.step, 4);
    assert!(summary.last.train_loss.is_finite() && summary.last.train_loss > 0.0);
    let err = TrainConfig::default().with_overrides(&[
        "kind=\"maml\"".to_string(),
        "data.sequence.trial_policy=\"model\"".to_string(),
    ]);
    assert!(err.unwrap_err().to_string().contains("trial_policy"));
}

/// The largest absolute difference, NaN on either side counting as infinite.
fn worst_gap(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| if x.is_finite() && y.is_finite() { (x - y).abs() } else { f32::INFINITY })
        .fold(0.0, |m: f32, d| if d > m { d } else { m })
}

/// Teacher forcing of the whole batch: the model's action at every step of
/// every episode, `(B K H, ACTION_DIM)` flattened.
fn teacher_forced(model: &icrl_trainer::model::IcrlModel, batch: &icrl_env::Batch) -> Vec<f32> {
    let (img, steps, _, _) = batch_tensors(batch, &Device::Cpu).unwrap();
    model
        .forward_sequences(&img, &steps, None, false)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap()
}

/// The attempts context with 3 episodes, batch 3, and `extra` overrides.
fn three_attempts(extra: &[&str]) -> TrainConfig {
    let mut ov: Vec<String> = [
        "data.batch_size=3",
        "data.sequence.episodes=3",
        "data.sequence.context=\"attempts\"",
        "model.block_size=156",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    ov.extend(extra.iter().map(|s| s.to_string()));
    TrainConfig::default().with_overrides(&ov).unwrap()
}

#[test]
fn played_attempts_are_the_models_closed_loop_after_its_own_attempts() {
    for extra in [&[][..], &["encoder.spatial_tokens=true", "model.block_size=201"][..]] {
        let cfg = three_attempts(extra);
        let model = build_model(&cfg, &Params::new(8)).unwrap();
        let b = builder(&cfg);
        let original = b.build(3, &mut rand_chacha::ChaCha8Rng::seed_from_u64(4)).unwrap();
        let mut played = original.clone();
        play_attempts(&model, &b, &mut played).unwrap();
        let (k, h) = (played.episodes, played.horizon);
        let pred = teacher_forced(&model, &played);
        for ep in 0..3 * k {
            let expert = StrokeEnv::new(played.setups[ep].task.clone(), cfg.env().clone())
                .unwrap()
                .expert_actions()
                .to_vec();
            let mut executed = Vec::new();
            let mut predicted = Vec::new();
            for t in 0..h {
                executed.extend_from_slice(
                    &played.steps[(ep * (h + 1) + t + 1) * OBS_DIM..][..ACTION_DIM],
                );
                predicted.extend_from_slice(&pred[(ep * h + t) * ACTION_DIM..][..ACTION_DIM]);
                assert_eq!(
                    played.targets[(ep * h + t) * ACTION_DIM..][..ACTION_DIM],
                    expert[t].to_array()
                );
            }
            // Every episode, the first included, is the model's closed loop
            // after the attempts before it (no noise is configured).
            let gap = worst_gap(&executed, &predicted);
            assert!(gap < 1e-4, "{extra:?} episode {ep}: teacher forcing differs by {gap}");
            let own = &played.steps[ep * (h + 1) * OBS_DIM..(ep + 1) * (h + 1) * OBS_DIM];
            assert_ne!(own, &original.steps[ep * (h + 1) * OBS_DIM..(ep + 1) * (h + 1) * OBS_DIM]);
        }
        assert_eq!(played.images, original.images);
    }
    // The gap helper itself fails on NaN.
    assert_eq!(worst_gap(&[f32::NAN], &[0.0]), f32::INFINITY);
}

#[test]
fn the_loss_on_the_played_image_tokens_is_the_loss_and_gradient_of_fresh_ones() {
    let cfg = three_attempts(&[]);
    let params = Params::new(8);
    let model = build_model(&cfg, &params).unwrap();
    let learner = icrl_trainer::learner::Learner::Icrl(model);
    let icrl_trainer::learner::Learner::Icrl(model) = &learner else { unreachable!() };
    let b = builder(&cfg);
    let mut played = b.build(3, &mut rand_chacha::ChaCha8Rng::seed_from_u64(4)).unwrap();
    let tokens = play_attempts(model, &b, &mut played).unwrap();
    assert_eq!(tokens.dims(), &[3, 3, model.image_tokens(), cfg.model.n_embd]);
    let reused = learner.loss_on(&played, Some(&tokens), true).unwrap();
    let fresh = learner.loss(&played, true).unwrap();
    let (r, f) = (reused.to_scalar::<f32>().unwrap(), fresh.to_scalar::<f32>().unwrap());
    assert!(r.is_finite() && (r - f).abs() <= 1e-6 * f.abs(), "losses {r} and {f}");
    // The gradient reaches the encoder through the reused tokens, as through fresh ones.
    let (gr, gf) = (reused.backward().unwrap(), fresh.backward().unwrap());
    let mut encoder_params = 0;
    for (name, v) in params.named() {
        let (a, z) = (gr.get(v.as_tensor()), gf.get(v.as_tensor()));
        assert_eq!(a.is_some(), z.is_some(), "{name}: a gradient on one side only");
        let (Some(a), Some(z)) = (a, z) else { continue };
        let (a, z): (Vec<f32>, Vec<f32>) = (
            a.flatten_all().unwrap().to_vec1().unwrap(),
            z.flatten_all().unwrap().to_vec1().unwrap(),
        );
        let gap = worst_gap(&a, &z);
        assert!(gap <= 1e-6, "{name}: gradients differ by {gap}");
        encoder_params += name.starts_with("enc") as usize;
    }
    assert!(encoder_params > 0, "no encoder parameter has a gradient");
}

#[test]
fn attempts_after_the_teachers_probes_read_in_one_pass_are_the_models_closed_loop() {
    let ov: Vec<String> = [
        "data.batch_size=3",
        "data.sequence.episodes=4",
        "data.sequence.context=\"attempts\"",
        "data.sequence.attempt_teacher=\"trilateration\"",
        "data.sequence.attempt_noise=0.0",
        "data.sequence.probe_noise=0.0",
        "model.block_size=208",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let cfg = TrainConfig::default().with_overrides(&ov).unwrap();
    let model = build_model(&cfg, &Params::new(8)).unwrap();
    let b = builder(&cfg);
    assert!(!b.teacher_plays(0) && b.teacher_plays(1) && b.teacher_plays(2) && !b.teacher_plays(3));
    let mut played = b.build(3, &mut rand_chacha::ChaCha8Rng::seed_from_u64(4)).unwrap();
    play_attempts(&model, &b, &mut played).unwrap();
    let (k, h) = (played.episodes, played.horizon);
    let pred = teacher_forced(&model, &played);
    for ep in 0..3 * k {
        let (mut executed, mut predicted, mut targets) = (Vec::new(), Vec::new(), Vec::new());
        for t in 0..h {
            executed
                .extend_from_slice(&played.steps[(ep * (h + 1) + t + 1) * OBS_DIM..][..ACTION_DIM]);
            predicted.extend_from_slice(&pred[(ep * h + t) * ACTION_DIM..][..ACTION_DIM]);
            targets.extend_from_slice(&played.targets[(ep * h + t) * ACTION_DIM..][..ACTION_DIM]);
        }
        if b.teacher_plays(ep % k) {
            // The teacher's probe is executed (no noise is configured) and is the target.
            assert_eq!(executed, targets, "episode {ep}");
        } else {
            // The first attempt and the trial are the model's own, the trial
            // after probes read in one pass: teacher forcing from scratch
            // gives the same actions.
            let gap = worst_gap(&executed, &predicted);
            assert!(gap < 1e-4, "episode {ep}: teacher forcing differs by {gap}");
        }
    }
}

#[test]
fn a_run_trains_on_its_own_attempts_and_the_settings_are_checked() {
    let ov: Vec<String> = [
        "steps=3",
        "eval.every=3",
        "eval.tasks=2",
        "eval.loss_sequences=2",
        "data.batch_size=2",
        "data.sequence.episodes=3",
        "data.sequence.context=\"attempts\"",
        "data.sequence.attempt_noise=0.05",
        "model.block_size=156",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let cfg = TrainConfig::default().with_overrides(&ov).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let summary = train(&cfg, dir.path(), &TrainOptions::default()).unwrap();
    assert_eq!(summary.last.step, 3);
    assert!(summary.last.train_loss.is_finite() && summary.last.test_one_shot.is_finite());
    for bad in
        ["data.sequence.pairing=\"cross\"", "data.sequence.trial_policy=\"model\"", "kind=\"maml\""]
    {
        let mut o = ov.clone();
        o.push(bad.to_string());
        assert!(TrainConfig::default().with_overrides(&o).is_err(), "{bad} must be refused");
    }
    let noise_alone =
        TrainConfig::default().with_overrides(&["data.sequence.attempt_noise=0.1".to_string()]);
    assert!(noise_alone.unwrap_err().to_string().contains("attempt_noise"));
}
