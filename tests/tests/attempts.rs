//! A model trained in the attempts context (no demonstration; its own attempts
//! and their rewards in context) crosses every boundary a default model does:
//! candle's closed loop and the runtime's (tract, the ONNX file, a KV cache
//! through three attempts) give the same learning curve on the same tasks.

use std::sync::Arc;

use candle_core::{Device, Tensor};
use icrl_env::{attempt_tasks, evaluate_attempts, Corpus, PoolSize, Split, TaskSampler};
use icrl_trainer::candle_policy::CandlePolicy;
use icrl_trainer::params::Params;
use icrl_trainer::train::build_model;
use icrl_trainer::TrainConfig;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

#[test]
fn attempts_replay_in_the_runtime_as_in_candle() {
    let ov: Vec<String> =
        ["data.sequence.episodes=3", "data.sequence.context=\"attempts\"", "model.block_size=156"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    let cfg = TrainConfig::default().with_overrides(&ov).unwrap();
    let params = Params::new(13);
    let model = build_model(&cfg, &params).unwrap();
    // Zero-initialised residual branches would hide cache bugs: perturb every
    // parameter, from a seeded stream.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let normal = Normal::new(0f32, 0.05).unwrap();
    for (_, v) in params.named() {
        let n = v.as_tensor().elem_count();
        let noise: Vec<f32> = (0..n).map(|_| normal.sample(&mut rng)).collect();
        let noise = Tensor::from_vec(noise, v.shape(), &Device::Cpu).unwrap();
        v.set(&(v.as_tensor() + noise).unwrap()).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("attempts.onnx");
    icrl_trainer::export::export_onnx(&params, &cfg, 0, &path).unwrap();
    let policy = icrl_runtime::IcrlPolicy::load(&path).unwrap();
    assert_eq!(policy.info().episodes, 3);

    let env = cfg.env().clone();
    let corpus = Arc::new(Corpus::synthetic(Default::default(), env.horizon).unwrap());
    let sampler =
        TaskSampler::new(corpus, Split::Test, PoolSize::All, 2, env.augment.clone()).unwrap();
    let tasks = attempt_tasks(&sampler, 3, 4).unwrap();
    let ours =
        evaluate_attempts(&mut CandlePolicy::new(&model, "candle"), &tasks, 3, &env, 4).unwrap();
    let theirs = evaluate_attempts(&mut policy.session(), &tasks, 3, &env, 4).unwrap();
    for (a, b) in ours.per_task.iter().flatten().zip(theirs.per_task.iter().flatten()) {
        let ok = (a - b).abs() <= 1e-4 * a.abs().max(b.abs()).max(1e-3);
        assert!(ok, "candle {a} vs runtime {b}");
    }
    assert_eq!(ours.per_task.iter().flatten().count(), 9);
    // The attempts differ from one another: the later ones read the earlier.
    assert!(ours.per_task.iter().any(|t| (t[0] - t[2]).abs() > 1e-6), "{:?}", ours.per_task);

    // The runtime's evaluation plays them too, and refuses more than the block holds.
    let spec = icrl_runtime::EvalSpec {
        measures: icrl_runtime::EvalMeasures { attempts: 3, ..Default::default() },
        ..icrl_runtime::EvalSpec::new(Split::Test, 2, 4)
    };
    let report = icrl_runtime::evaluate_policy(&policy, &spec, true).unwrap();
    let names: Vec<&str> = report.attempts.iter().map(|c| c.policy.as_str()).collect();
    assert_eq!(
        names[1..6],
        ["reward-trilateration", "reward-image", "reward-continuity", "reward-ink", "mean"]
    );
    assert_eq!(names[6], format!("{} then reward-continuity", names[0]));
    assert!(report.attempts.iter().all(|c| c.distance.len() == 3));
    let too_many = icrl_runtime::EvalSpec {
        measures: icrl_runtime::EvalMeasures { attempts: 4, ..spec.measures.clone() },
        ..spec
    };
    let err = icrl_runtime::evaluate_policy(&policy, &too_many, false).unwrap_err();
    assert!(err.to_string().contains("block_size"), "{err}");
}
