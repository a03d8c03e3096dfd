//! A model trained with a learned exploration (`explore.learned`, the
//! attempts context) trains its deviations by policy gradient, resumes them,
//! exports them in its metadata beside the mean-action graph, and the
//! runtime's evaluation plays its attempts with them.

use icrl_env::Split;
use icrl_runtime::{EvalSpec, IcrlPolicy};
use icrl_trainer::train::{train, TrainOptions};
use icrl_trainer::TrainConfig;

/// A tiny attempts run with the learned exploration, and `extra` overrides.
fn overrides(extra: &[&str]) -> Vec<String> {
    let base = [
        "steps=4",
        "eval.every=2",
        "eval.tasks=2",
        "eval.loss_sequences=2",
        "data.batch_size=4",
        "data.prefetch=1",
        "data.sequence.episodes=3",
        "data.sequence.context=\"attempts\"",
        "model.block_size=156",
        "explore.learned=true",
        "threads=1",
    ];
    base.iter().chain(extra).map(|s| s.to_string()).collect()
}

fn cfg(extra: &[&str]) -> TrainConfig {
    TrainConfig::default().with_overrides(&overrides(extra)).unwrap()
}

fn scales_of(path: &std::path::Path) -> Vec<f32> {
    let policy = IcrlPolicy::load(path).unwrap();
    policy.info().attempt_scales().unwrap().expect("the learned deviations")
}

#[test]
fn the_deviations_train_resume_export_and_play() {
    let cfg = cfg(&[]);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let full = train(&cfg, a.path(), &TrainOptions::default()).unwrap();
    let scales = scales_of(&full.onnx);
    assert_eq!(scales.len(), 2, "one per attempt before the trial: {scales:?}");
    assert!(scales.iter().all(|s| s.is_finite() && *s > 0.0), "{scales:?}");
    assert!(
        scales.iter().any(|s| (s - 0.15).abs() > 1e-6),
        "the policy gradient moves them from explore.init_scale: {scales:?}"
    );
    // Resumed from its step-2 checkpoint, the run ends where the full one did.
    train(&cfg, b.path(), &TrainOptions { stop_after: Some(2), ..Default::default() }).unwrap();
    let resumed =
        train(&cfg, b.path(), &TrainOptions { resume: true, ..Default::default() }).unwrap();
    assert_eq!(full.last.train_loss, resumed.last.train_loss);
    assert_eq!(scales_of(&resumed.onnx), scales);

    // The runtime plays the exploring curves with them; every policy is named so.
    let policy = IcrlPolicy::load(&full.onnx).unwrap();
    let spec = learned_curves();
    let report = icrl_runtime::evaluate_policy(&policy, &spec, true).unwrap();
    assert_eq!(report.attempts_explored.len(), report.attempts.len());
    assert!(report.attempts_explored.iter().all(|c| c.policy.ends_with("(explore learned)")));
    let deterministic = report.attempts[0].means();
    let explored = report.attempts_explored[0].means();
    assert_ne!(deterministic[0], explored[0], "attempt 1 is played with noise");
    // Asking for both explorations, or for more attempts than it learned, is refused.
    let both = EvalSpec {
        measures: icrl_runtime::EvalMeasures { attempt_noise: 0.1, ..spec.measures.clone() },
        ..spec.clone()
    };
    assert!(icrl_runtime::evaluate_policy(&policy, &both, false).is_err());
    let err = icrl_runtime::policy_eval::exploration(
        policy.info(),
        &EvalSpec {
            measures: icrl_runtime::EvalMeasures { attempts: 4, ..spec.measures.clone() },
            ..spec.clone()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("learned deviations for 2"), "{err}");
}

#[test]
fn a_model_without_learned_deviations_is_refused_and_bad_settings_are_errors() {
    let plain = cfg(&["explore.learned=false", "steps=1", "eval.every=1"]);
    let dir = tempfile::tempdir().unwrap();
    let run = train(&plain, dir.path(), &TrainOptions::default()).unwrap();
    let policy = IcrlPolicy::load(&run.onnx).unwrap();
    assert_eq!(policy.info().attempt_scales().unwrap(), None);
    let spec = learned_curves();
    let err = icrl_runtime::evaluate_policy(&policy, &spec, false).unwrap_err().to_string();
    assert!(err.contains("no learned attempt noise"), "{err}");

    let bad = |extra: &[&str]| {
        TrainConfig::default().with_overrides(&overrides(extra)).unwrap_err().to_string()
    };
    assert!(bad(&["explore.group=3"]).contains("divide data.batch_size"));
    assert!(bad(&["data.sequence.attempt_noise=0.3"]).contains("replaces"));
    assert!(bad(&["data.sequence.context=\"demonstrations\""]).contains("attempts"));
    assert!(bad(&["explore.init_scale=0"]).contains("init_scale"));
}

/// Three attempts on two held-out tasks, the exploring curves with the
/// model's learned deviations.
fn learned_curves() -> EvalSpec {
    EvalSpec {
        measures: icrl_runtime::EvalMeasures {
            attempts: 3,
            attempt_noise_learned: true,
            ..Default::default()
        },
        ..EvalSpec::new(Split::Test, 2, 4)
    }
}
