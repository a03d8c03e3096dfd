//! Regression tests over every model in models/, through the same gate users
//! run (`icrl-run check models/*`, [`icrl_runtime::check`]): each file loads,
//! its backend-test data sets replay in tract within 1e-4, and its recorded
//! evaluation (`eval.json`; for a MAML model the adaptation curve) is
//! reproduced on the same seeds within the tolerance the gate states
//! (`eval.json`'s, else 2e-5 on every mean and on each step of the one-shot
//! curve: 100 times the largest shift measured across tract's AVX-512, AVX2
//! and SSE paths), not within the figure's 95% interval. Every shipped file
//! is sealed. Models trained on Omniglot re-run their figures only when
//! OMNIGLOT_DIR is set.

use std::path::Path;

use icrl_runtime::check::{check_model, CheckOptions, Status};

#[test]
fn every_shipped_model_replays_its_test_data_and_its_figures() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut checked = 0;
    for entry in std::fs::read_dir(&root).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.join("model.onnx").exists() {
            continue;
        }
        let bytes = std::fs::read(dir.join("model.onnx")).unwrap();
        assert!(
            matches!(icrl_env::integrity::verify(&bytes), Ok(icrl_env::integrity::Integrity::Verified { .. })),
            "{}: a shipped model must carry a valid seal (`icrl-run seal`)",
            dir.display()
        );
        let c = check_model(&dir, &CheckOptions::default());
        for f in &c.figures {
            eprintln!("{} {}: {:.6} now, {:.6} recorded (tolerance {:.0e})", dir.display(), f.figure, f.now, f.recorded, f.tolerance);
        }
        match c.status {
            Status::Pass => {}
            Status::Skipped => eprintln!("NOTICE: {}: {}", dir.display(), c.message.unwrap_or_default()),
            _ => panic!("{}: {:?} {:?}\n{:#?}", dir.display(), c.status, c.message, c.figures.iter().filter(|f| !f.pass).collect::<Vec<_>>()),
        }
        checked += 1;
    }
    assert!(checked >= 4, "the four shipped models in {}", root.display());
}
