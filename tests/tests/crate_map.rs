//! The crate map of the README holds: `env` has no ML dependency, the kernels
//! stand alone below the trainer, `runtime` never
//! depends on candle, and only the sweep (and this unpublished test crate,
//! whose fuzz harness feeds every crate) depends on `trainer`.

use std::process::Command;

fn tree(package: &str) -> String {
    let out = Command::new(env!("CARGO"))
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none", "-p", package])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

fn names(tree: &str) -> Vec<String> {
    tree.lines().filter_map(|l| l.split_whitespace().next()).map(String::from).collect()
}

#[test]
fn env_has_no_ml_dependency() {
    let deps = names(&tree("icrl-env"));
    for banned in ["candle-core", "tract-onnx", "tract-core", "icrl-trainer", "icrl-runtime"] {
        assert!(!deps.iter().any(|d| d == banned), "icrl-env depends on {banned}");
    }
}

#[test]
fn runtime_never_depends_on_candle_or_the_trainer() {
    let deps = names(&tree("icrl-runtime"));
    assert!(deps.iter().any(|d| d == "tract-onnx"), "the runtime runs models with tract");
    assert!(deps.iter().any(|d| d == "icrl-env"));
    for d in &deps {
        assert!(!d.starts_with("candle"), "icrl-runtime depends on {d}");
        assert_ne!(d, "icrl-trainer");
    }
}

#[test]
fn only_the_sweep_and_the_test_crate_depend_on_the_trainer_and_nothing_on_the_sweep() {
    let out = Command::new(env!("CARGO"))
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
            "-i",
            "icrl-trainer",
            "--workspace",
        ])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree -i icrl-trainer: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut users = names(&String::from_utf8(out.stdout).expect("utf-8"));
    users.sort();
    users.dedup();
    assert_eq!(users, ["icrl-sweep", "icrl-tests", "icrl-trainer"], "who depends on the trainer");
    let out = Command::new(env!("CARGO"))
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
            "-i",
            "icrl-sweep",
            "--workspace",
        ])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("cargo tree runs");
    let mut sweep_users = names(&String::from_utf8(out.stdout).expect("utf-8"));
    sweep_users.sort();
    sweep_users.dedup();
    assert_eq!(sweep_users, ["icrl-sweep", "icrl-tests"], "who depends on the sweep");
    let sweep = names(&tree("icrl-sweep"));
    for needed in ["icrl-trainer", "icrl-runtime", "icrl-env"] {
        assert!(sweep.iter().any(|d| d == needed), "icrl-sweep uses {needed} as a library");
    }
}

#[test]
fn the_python_package_builds_on_the_runtime_and_env_never_on_candle() {
    let deps = names(&tree("icrl-python"));
    for needed in ["icrl-runtime", "icrl-env", "pyo3"] {
        assert!(deps.iter().any(|d| d == needed), "icrl-python uses {needed}");
    }
    for d in &deps {
        assert!(
            !d.starts_with("candle") && d != "icrl-trainer" && d != "icrl-sweep",
            "icrl-python depends on {d}"
        );
    }
}

#[test]
fn the_kernels_stand_alone_below_the_trainer() {
    let deps = names(&tree("icrl-kernels"));
    assert!(deps.iter().any(|d| d == "candle-core"), "the kernels are candle ops");
    for d in &deps {
        assert!(!d.starts_with("icrl-") || d == "icrl-kernels", "icrl-kernels depends on {d}");
        assert!(!d.starts_with("tract") && d != "candle-nn", "icrl-kernels depends on {d}");
    }
    assert!(names(&tree("icrl-trainer")).iter().any(|d| d == "icrl-kernels"));
    // The runtime runs tract, never the trainer's kernels.
    assert!(!names(&tree("icrl-runtime")).iter().any(|d| d == "icrl-kernels"));
}
