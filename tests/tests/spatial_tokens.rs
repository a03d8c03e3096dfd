//! A model with spatial image tokens (`encoder.spatial_tokens`: one token per
//! cell of the encoder's final map) crosses every boundary a default model
//! does: candle's closed loop and the runtime's (tract, the ONNX file, a KV
//! cache fed 16 image tokens per episode) agree on the same tasks.

use std::sync::Arc;

use icrl_env::evaluation::one_shot::{evaluate, sample_eval_tasks};
use icrl_env::{Corpus, Pairing, PoolSize, Split, TaskSampler};
use icrl_kernels::testing::{randn, reseed};
use icrl_trainer::candle_policy::CandlePolicy;
use icrl_trainer::params::Params;
use icrl_trainer::train::build_model;
use icrl_trainer::TrainConfig;

#[test]
fn spatial_tokens_replay_in_the_runtime_as_in_candle() {
    let cfg = TrainConfig::default()
        .with_overrides(&[
            "encoder.spatial_tokens=true".to_string(),
            "model.block_size=134".to_string(),
        ])
        .unwrap();
    let params = Params::new(11);
    let model = build_model(&cfg, &params).unwrap();
    // Zero-initialised residual branches would hide encoder bugs: perturb every parameter.
    for (i, (_, v)) in params.named().into_iter().enumerate() {
        reseed(i as u64);
        let noise = randn(0.0, 0.05, v.shape());
        v.set(&(v.as_tensor() + noise).unwrap()).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("spatial.onnx");
    icrl_trainer::export::export_onnx(&params, &cfg, 0, &path).unwrap();
    let policy = icrl_runtime::IcrlPolicy::load(&path).unwrap();
    assert_eq!(policy.info().image_tokens, 16);

    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let sampler =
        TaskSampler::new(corpus, Split::Test, PoolSize::All, 2, env.augment.clone()).unwrap();
    let tasks = sample_eval_tasks(&sampler, Pairing::Same, 3, 4).unwrap();
    let ours = evaluate(&mut CandlePolicy::new(&model, "candle"), &tasks, &env, 4).unwrap();
    let theirs = evaluate(&mut policy.session(), &tasks, &env, 4).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-4 * a.abs().max(b.abs()).max(1e-3);
    for (a, b) in [(ours.zero_shot, theirs.zero_shot), (ours.one_shot, theirs.one_shot)] {
        let (a, b) = (a.unwrap().mean, b.unwrap().mean);
        assert!(close(a, b), "candle {a} vs runtime {b}");
    }
    for (a, b) in ours.one_shot_by_step.iter().zip(&theirs.one_shot_by_step) {
        assert!(close(*a, *b), "per step: candle {a} vs runtime {b}");
    }
    // The cache holds 16 image tokens per episode: a context of 2 x (16 + 51).
    let mut s = policy.session();
    icrl_env::Policy::begin_episode(
        &mut s,
        &icrl_env::GoalImage { size: 32, pixels: vec![0.0; 1024] },
    )
    .unwrap();
    assert_eq!(s.context_len(), 16);
}
