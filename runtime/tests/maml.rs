//! The MAML runtime on the shipped MAML model: it loads (and the two kinds
//! refuse each other's files with a clear message), adaptation in tract lowers
//! the support loss and the trial distance, the agent never changes the
//! meta-learned weights, and the `maml` and `compare` commands work and reject
//! bad arguments with code 2.

use std::path::{Path, PathBuf};
use std::process::Command;

use icrl_env::{evaluate_demos, Policy};
use icrl_runtime::policy_eval::task_set;
use icrl_runtime::{AdaptConfig, EvalSpec, IcrlPolicy, MamlPolicy};

fn maml_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/maml-tiny-synthetic/model.onnx")
}

fn icrl_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx")
}

fn spec(tasks: usize) -> EvalSpec {
    EvalSpec::new(icrl_env::Split::Test, tasks, 3)
}

#[test]
fn each_kind_refuses_the_other_kinds_file() {
    let err = IcrlPolicy::load(maml_path()).err().unwrap().to_string();
    assert!(err.contains("maml-policy") && err.contains("icrl-run maml"), "{err}");
    let err = MamlPolicy::load(icrl_path()).err().unwrap().to_string();
    assert!(err.contains("icrl-policy"), "{err}");
    let bytes = std::fs::read(maml_path()).unwrap();
    let err =
        MamlPolicy::from_bytes(&bytes[..bytes.len() / 2], "half.onnx").err().unwrap().to_string();
    assert!(err.contains("half.onnx"), "{err}");
}

#[test]
fn adaptation_lowers_the_support_loss_and_the_trial_distance() {
    let maml = MamlPolicy::load(maml_path()).unwrap();
    let set = task_set(maml.info(), &spec(8)).unwrap();
    let before = maml.meta_weights();
    let mut agent = maml.agent(AdaptConfig { steps: 8, ..Default::default() });
    let adapted = evaluate_demos(&mut agent, &set.tasks, 4, &set.env, 3).unwrap();
    let losses = agent.backend.losses.clone();
    assert_eq!(losses.len(), 8);
    assert!(losses[7] < losses[0], "support loss {losses:?}");
    assert_eq!(agent.demonstrations().len(), 4);
    let mut unadapted = maml.agent(AdaptConfig { steps: 0, ..Default::default() });
    let zero = evaluate_demos(&mut unadapted, &set.tasks, 4, &set.env, 3).unwrap();
    assert!(adapted.mean < zero.mean, "adapted {adapted} vs unadapted {zero}");
    // The meta-learned starting point is untouched, and a reset returns to it.
    assert_eq!(before, maml.meta_weights());
    agent.reset().unwrap();
    let again = evaluate_demos(&mut agent, &set.tasks, 4, &set.env, 3).unwrap();
    assert_eq!(
        again, adapted,
        "adaptation is deterministic and starts from the meta weights each task"
    );
}

fn icrl_run() -> Command {
    Command::new(env!("CARGO_BIN_EXE_icrl-run"))
}

#[test]
fn the_maml_and_compare_commands_work_and_reject_bad_arguments() {
    let out = icrl_run()
        .arg("maml")
        .arg("--model")
        .arg(maml_path())
        .args(["--tasks", "4", "--steps", "4", "--episodes", "2", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let steps: Vec<u64> =
        v["by_steps"].as_array().unwrap().iter().map(|p| p["x"].as_u64().unwrap()).collect();
    assert_eq!(steps, vec![0, 1, 2, 4]);

    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("cmp.png");
    let out = icrl_run()
        .arg("compare")
        .arg("--icrl")
        .arg(icrl_path())
        .arg("--maml")
        .arg(maml_path())
        .args(["--tasks", "3", "--max-episodes", "4", "--steps", "2", "--json", "--png"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["maml"].as_array().unwrap().len(), 4, "0, 1, 2, 4 episodes");
    assert_eq!(v["maml_one_pass"].as_array().unwrap().len(), 4);
    // No demonstration and no step: both MAML curves start at the same point.
    assert_eq!(v["maml"][0]["distance"], v["maml_one_pass"][0]["distance"]);
    assert_eq!(v["icrl"].as_array().unwrap().len(), 2, "0 and 1 episodes");
    assert!(png.exists() && std::fs::metadata(&png).unwrap().len() > 1000);
    // A model whose context holds four episodes is scored after 0 to 3
    // demonstrations.
    let four =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-attempts-synthetic/model.onnx");
    let out = icrl_run()
        .arg("compare")
        .arg("--icrl")
        .arg(&four)
        .arg("--maml")
        .arg(maml_path())
        .args(["--tasks", "2", "--max-episodes", "1", "--steps", "1", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let xs: Vec<u64> =
        v["icrl"].as_array().unwrap().iter().map(|p| p["x"].as_u64().unwrap()).collect();
    assert_eq!(xs, vec![0, 1, 2, 3]);

    for (what, args) in [
        ("negative inner lr", vec!["--inner-lr", "-1"]),
        ("zero batch", vec!["--batch-episodes", "0"]),
        ("nan inner lr", vec!["--inner-lr", "NaN"]),
    ] {
        let out = icrl_run()
            .arg("maml")
            .arg("--model")
            .arg(maml_path())
            .args(["--tasks", "1"])
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{what}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let out = icrl_run().arg("maml").arg("--model").arg(icrl_path()).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "an ICRL file given to maml");
    let out = icrl_run().arg("info").arg(maml_path()).output().unwrap();
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("maml-policy"));
}
