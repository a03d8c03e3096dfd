//! Regression tests over every model in models/: its backend-test data set
//! replays in tract within 1e-4, and its recorded evaluation figures
//! (`eval.json`, written by `icrl-run eval --json`) are reproduced on the same
//! seeds within their 95% interval (for a MAML model, `icrl-run maml --json`:
//! the adaptation curve). Models trained on Omniglot are checked only when
//! OMNIGLOT_DIR is set.

use std::path::Path;

use icrl_runtime::{evaluate_policy, AdaptConfig, EvalSpec, IcrlPolicy, MamlPolicy};

#[test]
fn every_shipped_model_replays_its_test_data_and_its_figures() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut checked = 0;
    for entry in std::fs::read_dir(&root).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.join("model.onnx").exists() {
            continue;
        }
        let err = icrl_runtime::regress::replay_test_data_set(&dir).unwrap();
        assert!(err < 1e-4, "{}: tract differs from the recorded outputs by {err:.2e}", dir.display());
        let eval_path = dir.join("eval.json");
        let recorded: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&eval_path).unwrap_or_else(|_| panic!("{} has no eval.json", dir.display()))).unwrap();
        let maml = recorded.get("by_steps").is_some();
        let source = recorded["source"].as_str().unwrap();
        if source == "omniglot" && std::env::var_os("OMNIGLOT_DIR").is_none() {
            eprintln!("NOTICE: OMNIGLOT_DIR is unset; skipping the figures of {}", dir.display());
            checked += 1;
            continue;
        }
        if maml {
            check_maml_curve(&dir, &recorded);
            checked += 1;
            continue;
        }
        let policy = IcrlPolicy::load(dir.join("model.onnx")).unwrap();
        let spec = EvalSpec {
            split: serde_json::from_value(recorded["split"].clone()).unwrap(),
            tasks: recorded["tasks"].as_u64().unwrap() as usize,
            source: Some(serde_json::from_value(recorded["source"].clone()).unwrap()),
            n: Some(recorded["n"].as_str().unwrap().parse().unwrap()),
            pairing: Some(serde_json::from_value(recorded["pairing"].clone()).unwrap()),
            seed: recorded["seed"].as_u64().unwrap(),
            constant_reward: false,
        };
        let now = evaluate_policy(&policy, &spec, false).unwrap();
        let (want, got) = (&recorded["rows"][0], &now.rows[0]);
        for (key, have) in [("zero_shot", got.zero_shot), ("one_shot", got.one_shot)] {
            let have = have.unwrap();
            let mean = want[key]["mean"].as_f64().unwrap();
            let hw = want[key]["half_width"].as_f64().unwrap();
            assert!((have.mean - mean).abs() <= hw, "{} {key}: {} now, {mean} ± {hw} recorded", dir.display(), have.mean);
        }
        checked += 1;
    }
    assert!(checked >= 1, "no models found in {}", root.display());
}

/// Re-runs the recorded adaptation curve (same tasks, demonstrations and steps).
fn check_maml_curve(dir: &Path, recorded: &serde_json::Value) {
    let policy = MamlPolicy::load(dir.join("model.onnx")).unwrap();
    let spec: EvalSpec = serde_json::from_value(recorded["spec"].clone()).unwrap();
    let adapt: AdaptConfig = serde_json::from_value(recorded["adapt"].clone()).unwrap();
    let episodes = recorded["episodes"].as_u64().unwrap() as usize;
    let points = recorded["by_steps"].as_array().unwrap();
    let steps: Vec<usize> = points.iter().map(|p| p["x"].as_u64().unwrap() as usize).collect();
    let now = icrl_runtime::compare::adaptation_curve(&policy, &spec, episodes, &steps, adapt).unwrap();
    for (want, got) in points.iter().zip(&now) {
        let (mean, hw) = (want["distance"]["mean"].as_f64().unwrap(), want["distance"]["half_width"].as_f64().unwrap());
        assert!((got.distance.mean - mean).abs() <= hw, "{} after {} steps: {} now, {mean} ± {hw} recorded", dir.display(), got.x, got.distance.mean);
    }
}
