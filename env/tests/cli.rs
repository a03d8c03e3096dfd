//! End-to-end checks of the `icrl-env` binary: every subcommand runs, writes
//! what it says, and bad input exits with code 2 and a clear message.

use std::process::Command;

fn icrl_env() -> Command {
    Command::new(env!("CARGO_BIN_EXE_icrl-env"))
}

#[test]
fn demo_render_and_baselines_work_on_synthetic_glyphs() {
    let dir = tempfile::tempdir().unwrap();
    let demo = dir.path().join("demo.json");
    let out = icrl_env().args(["demo", "--split", "test", "--index", "2", "--seed", "4", "--out"]).arg(&demo).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let parsed = icrl_env::DemoFile::read(&demo).unwrap();
    assert_eq!(parsed.horizon, 50);

    let png = dir.path().join("demo.png");
    let out = icrl_env().args(["render", "--demo"]).arg(&demo).arg("--out").arg(&png).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (3 * 256 + 16, 256));

    let out = icrl_env().args(["baselines", "--n", "16", "--tasks", "20", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    let get = |policy: &str, split: &str, ep: &str| {
        rows.iter().find(|r| r["policy"] == policy && r["split"] == split).unwrap()[ep]["mean"].as_f64().unwrap()
    };
    assert_eq!(get("expert", "test", "one_shot"), 0.0);
    assert!(get("copy", "test", "one_shot") < 0.01);
    // F-PS memorises 16 training tasks: perfect on them, no better than the mean on held-out ones.
    assert!(get("F-PS", "train", "zero_shot") < 0.01);
    assert!(get("F-PS", "test", "one_shot") > 0.1);
    assert!(rows.iter().any(|r| r["policy"] == "copy" && r["zero_shot"].is_null()));
}

#[test]
fn bad_input_exits_2_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"format\": \"icrl-demo\", \"version\": 9}").unwrap();
    let out = icrl_env().args(["render", "--demo"]).arg(&bad).arg("--out").arg(dir.path().join("x.png")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unsupported version 9"));
    assert!(!dir.path().join("x.png").exists());

    let out = icrl_env().args(["stats", "--data", "/nonexistent/omniglot"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/omniglot"));

    let out = icrl_env().args(["baselines", "--n", "0"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn stats_reports_the_omniglot_counts() {
    if std::env::var_os("OMNIGLOT_DIR").is_none() {
        eprintln!("NOTICE: OMNIGLOT_DIR is unset; skipping the stats check");
        return;
    }
    let out = icrl_env().args(["stats", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["all"]["alphabets"].as_array().unwrap().len(), 8);
    assert_eq!(v["all"]["characters"], 242);
    assert_eq!(v["all"]["drawings"], 4840);
    assert_eq!(v["test"]["characters"], 57);
    assert_eq!(v["test"]["drawings"], 1140);
}
