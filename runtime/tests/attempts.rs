//! The attempts evaluation, the attempts gallery and the order-free score on
//! the shipped model, through the library and the command line.

use std::path::{Path, PathBuf};
use std::process::Command;

use icrl_runtime::{EvalSpec, IcrlPolicy};

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx")
}

#[test]
fn own_attempts_are_played_after_each_other_beside_the_references() {
    let policy = IcrlPolicy::load(shipped()).unwrap();
    let spec = EvalSpec {
        measures: icrl_runtime::EvalMeasures { attempts: 2, ..Default::default() },
        ..EvalSpec::new(icrl_env::Split::Test, 6, 5)
    };
    let r = icrl_runtime::evaluate_policy(&policy, &spec, true).unwrap();
    let names: Vec<&str> = r.attempts.iter().map(|c| c.policy.as_str()).collect();
    assert_eq!(
        names[1..6],
        ["reward-trilateration", "reward-image", "reward-continuity", "reward-ink", "mean"]
    );
    assert_eq!(names[6], format!("{} then reward-continuity", names[0]));
    // Attempt 1 is the zero-shot episode on the same tasks and seeds.
    let model = &r.attempts[0];
    assert!((model.distance[0].mean - r.rows[0].zero_shot.unwrap().mean).abs() < 1e-12);
    assert_eq!(model.per_task.len(), 6);
    // The mean policy ignores its context; the ink oracle learns from one circle.
    let mean = &r.attempts[5];
    assert!((mean.distance[0].mean - mean.distance[1].mean).abs() < 1e-12);
    let ink = &r.attempts[4];
    assert!(ink.distance[1].mean < ink.distance[0].mean);
    // So does the oracle told only what the model is told, from its own first attempt.
    let image = &r.attempts[2];
    assert!(image.distance[1].mean < image.distance[0].mean, "{image:?}");
    // Handed the model's own attempt 1, the continuity floor plays the
    // model's figure first and learns from it.
    let relay = &r.attempts[6];
    assert!((relay.distance[0].mean - model.distance[0].mean).abs() < 1e-12, "{relay:?}");
    assert!(relay.distance[1].mean < relay.distance[0].mean, "{relay:?}");
    // The shipped model's block holds two episodes: a third attempt is bad input.
    let three = EvalSpec {
        measures: icrl_runtime::EvalMeasures { attempts: 3, ..spec.measures.clone() },
        ..spec.clone()
    };
    let err = icrl_runtime::evaluate_policy(&policy, &three, false).unwrap_err();
    assert!(err.is_bad_input() && err.to_string().contains("block_size"), "{err}");
    // The order-free score is never above the per-step one.
    let free = EvalSpec {
        pairing: Some(icrl_env::Pairing::Transfer),
        measures: icrl_runtime::EvalMeasures { order_free: true, ..spec.measures.clone() },
        ..spec
    };
    let r = icrl_runtime::evaluate_policy(&policy, &free, true).unwrap();
    assert_eq!(r.order_free[0].0, r.rows[0].policy);
    assert!(r.order_free[0].1.mean <= r.rows[0].one_shot.unwrap().mean + 1e-12);
    assert!(r.order_free.iter().any(|(n, _)| n == "mean"));
}

#[test]
fn the_cli_prints_and_draws_the_curves_and_the_gallery_shows_the_attempts() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("curves.png");
    let o = Command::new(env!("CARGO_BIN_EXE_icrl-run"))
        .args(["eval", "--tasks", "2", "--seed", "3", "--attempts", "2", "--attempts-png"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("attempt 2") && out.contains("reward-trilateration"), "{out}");
    assert!(image::open(&png).is_ok());
    // Its log (stderr, a pipe here) notes each part as it ends.
    let log = String::from_utf8_lossy(&o.stderr);
    for part in ["one-shot and zero-shot done", "the reference mean done", "2 attempts done"] {
        assert!(log.contains("icrl-run: eval on 2 test tasks: ") && log.contains(part), "{log}");
    }
    // Three attempts do not fit the shipped model: exit 2, naming the block.
    let o = Command::new(env!("CARGO_BIN_EXE_icrl-run"))
        .args(["eval", "--tasks", "2", "--attempts", "3"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("block_size"));
    // The gallery: the goal, then each attempt of the model, a row per task.
    let g = dir.path().join("g.png");
    let o = Command::new(env!("CARGO_BIN_EXE_icrl-run"))
        .args(["gallery", "--models"])
        .arg(shipped())
        .args(["--tasks", "2", "--side", "48", "--attempts", "2", "--json", "--png"])
        .arg(&g)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(image::open(&g).unwrap().to_rgb8().dimensions(), (3 * 48, 24 + 2 * (48 + 24)));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["distances"][0][0].as_array().unwrap().len(), 2);
}
