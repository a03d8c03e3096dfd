//! Regression tests over every model in models/, through the same gate users
//! run (`icrl-run check models/*`, [`icrl_runtime::report::check`]): each file loads,
//! its backend-test data sets replay in tract within 1e-4, and its recorded
//! evaluation (`eval.json`; for a MAML model the adaptation curve) is
//! reproduced on the same seeds within the tolerance the gate states
//! (`eval.json`'s, else 2e-5 on every mean and on each step of the one-shot
//! curve: 100 times the largest shift measured across tract's AVX-512, AVX2
//! and SSE paths), not within the figure's 95% interval. Every shipped file
//! is sealed. Models trained on Omniglot re-run their figures only when
//! OMNIGLOT_DIR is set.

use std::path::Path;

use icrl_runtime::report::check::{check_model, CheckOptions, Status};

/// The shipped model folders, one test each so that the test harness checks
/// them in parallel (each check is one sequential closed-loop evaluation).
const SHIPPED: [&str; 6] = [
    "tiny-synthetic",
    "tiny-omniglot",
    "maml-tiny-synthetic",
    "maml-tiny-omniglot",
    "tiny-attempts-synthetic",
    "tiny-attempts-omniglot",
];

fn models_root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

fn check_shipped(name: &str) {
    let dir = models_root().join(name);
    let bytes = std::fs::read(dir.join("model.onnx")).unwrap();
    assert!(
        matches!(
            icrl_model_file::integrity::verify(&bytes),
            Ok(icrl_model_file::integrity::Integrity::Verified { .. })
        ),
        "{}: a shipped model must carry a valid seal (`icrl-run seal`)",
        dir.display()
    );
    let c = check_model(&dir, &CheckOptions::default());
    for f in &c.figures {
        eprintln!(
            "{} {}: {:.6} now, {:.6} recorded (tolerance {:.0e})",
            dir.display(),
            f.figure,
            f.now,
            f.recorded,
            f.tolerance
        );
    }
    match c.status {
        Status::Pass => {}
        Status::Skipped => icrl_test_support::test_input::missing(
            &dir.display().to_string(),
            &c.message.unwrap_or_default(),
        ),
        _ => panic!(
            "{}: {:?} {:?}\n{:#?}",
            dir.display(),
            c.status,
            c.message,
            c.figures.iter().filter(|f| !f.pass).collect::<Vec<_>>()
        ),
    }
}

#[test]
fn every_model_folder_is_checked() {
    let mut found: Vec<String> = std::fs::read_dir(models_root())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|d| d.join("model.onnx").exists())
        .map(|d| d.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    found.sort();
    let mut listed: Vec<String> = SHIPPED.iter().map(|s| s.to_string()).collect();
    listed.sort();
    assert_eq!(
        found, listed,
        "a model folder in models/ without its test here (add it to SHIPPED and a #[test])"
    );
}

#[test]
fn tiny_synthetic_replays_its_test_data_and_its_figures() {
    check_shipped(SHIPPED[0]);
}

#[test]
fn tiny_omniglot_replays_its_test_data_and_its_figures() {
    check_shipped(SHIPPED[1]);
}

#[test]
fn maml_tiny_synthetic_replays_its_test_data_and_its_curve() {
    check_shipped(SHIPPED[2]);
}

#[test]
fn maml_tiny_omniglot_replays_its_test_data_and_its_curve() {
    check_shipped(SHIPPED[3]);
}

#[test]
fn tiny_attempts_synthetic_replays_its_test_data_its_figures_and_its_attempts() {
    check_shipped(SHIPPED[4]);
}

#[test]
fn tiny_attempts_omniglot_replays_its_test_data_its_figures_and_its_attempts() {
    check_shipped(SHIPPED[5]);
}
