//! The regression gate (`icrl-run check`, `bless`) on copies of the shipped
//! default model: a blessed folder passes; slightly changed weights and an
//! eval.json edited to a better number regress (exit 1, the figure named);
//! a missing model, a truncated data set and an eval.json from a newer
//! format are bad input (exit 2); the JSON output has its documented fields.

use std::path::{Path, PathBuf};
use std::process::Command;

use icrl_runtime::report::check::{bless, check_model, BlessSpec, CheckOptions, Status};
use prost::Message;

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic")
}

/// A copy of the shipped default model, blessed on 20 tasks (fast to check).
fn blessed_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(shipped().join("model.onnx"), dir.path().join("model.onnx")).unwrap();
    let set = dir.path().join("test_data_set_0");
    std::fs::create_dir(&set).unwrap();
    for entry in std::fs::read_dir(shipped().join("test_data_set_0")).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, set.join(p.file_name().unwrap())).unwrap();
    }
    bless(dir.path(), &BlessSpec { tasks: Some(20), ..Default::default() }).unwrap();
    dir
}

fn run_check(dirs: &[&Path], extra: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_icrl-run"))
        .arg("check")
        .args(dirs)
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.code(),
        format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)),
    )
}

#[test]
fn a_blessed_model_passes_and_reproduces_its_figures_exactly_here() {
    let dir = blessed_copy();
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("eval.json")).unwrap())
            .unwrap();
    assert_eq!(eval["format_version"], 1);
    assert_eq!(eval["tolerance"], icrl_runtime::report::check::DEFAULT_TOLERANCE);
    assert_eq!(eval["tasks"], 20);
    let c = check_model(dir.path(), &CheckOptions::default());
    assert_eq!(c.status, Status::Pass, "{c:?}");
    assert_eq!(c.kind.as_deref(), Some("icrl-policy"));
    let names: Vec<&str> = c.figures.iter().map(|f| f.figure.as_str()).collect();
    assert_eq!(&names[..3], ["test_data_set_0", "zero_shot", "one_shot"]);
    assert!(names[3].starts_with("one_shot_step_"), "{names:?}");
    // On the host that blessed it, the re-run is the same computation (up to
    // the last digit that serde_json's default parser may round).
    for f in &c.figures[1..] {
        assert!((f.now - f.recorded).abs() < 1e-15, "{f:?}");
    }
    // A file beside the folders (models/README.md in `models/*`) is ignored, not an error.
    let readme = dir.path().join("README.md");
    std::fs::write(&readme, "notes").unwrap();
    let (code, out) = run_check(&[dir.path(), &readme], &[]);
    assert_eq!(code, Some(0), "{out}");
    assert!(
        out.contains("1 passed, 0 regressed, 0 bad input, 0 skipped")
            && out.contains("README.md is a file"),
        "{out}"
    );
    let (code, _) = run_check(&[&readme], &[]);
    assert_eq!(code, Some(2), "nothing to check");
}

/// Scales every weight of the action head by `factor`.
fn perturb(onnx: &Path, factor: f32) {
    let mut model = tract_onnx::pb::ModelProto::decode(&std::fs::read(onnx).unwrap()[..]).unwrap();
    let graph = model.graph.as_mut().unwrap();
    let mut changed = 0;
    for t in graph.initializer.iter_mut().filter(|t| t.name.starts_with("head") && t.data_type == 1)
    {
        if t.raw_data.is_empty() {
            t.float_data.iter_mut().for_each(|v| *v *= factor);
        } else {
            let scaled: Vec<u8> = t
                .raw_data
                .chunks_exact(4)
                .flat_map(|c| (f32::from_le_bytes([c[0], c[1], c[2], c[3]]) * factor).to_le_bytes())
                .collect();
            t.raw_data = scaled;
        }
        changed += 1;
    }
    assert!(
        changed > 0,
        "no head initializer in {}: {:?}",
        onnx.display(),
        graph.initializer.iter().map(|t| &t.name).collect::<Vec<_>>()
    );
    // Another model, not a damaged one: sealed anew, as an export would be.
    model.metadata_props.retain(|e| {
        e.key != icrl_model_file::integrity::MARKER_KEY
            && e.key != icrl_model_file::integrity::DIGEST_KEY
    });
    std::fs::write(onnx, icrl_model_file::integrity::seal(&model.encode_to_vec()).unwrap())
        .unwrap();
}

#[test]
fn bless_records_a_data_set_from_the_runtimes_own_outputs() {
    let dir = blessed_copy();
    let o = Command::new(env!("CARGO_BIN_EXE_icrl-run"))
        .args(["bless"])
        .arg(dir.path())
        .args(["--tasks", "5", "--data-set"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let set = dir.path().join("test_data_set_1");
    let files = |p: &Path| std::fs::read_dir(p).unwrap().count();
    assert_eq!(
        files(&set),
        files(&dir.path().join("test_data_set_0")),
        "the same inputs and outputs"
    );
    // tract reproduces its own outputs exactly, and the exporter's within 1e-4.
    assert_eq!(
        icrl_runtime::data_set_replay::replay_data_set(&dir.path().join("model.onnx"), &set)
            .unwrap(),
        0.0
    );
    let c = check_model(dir.path(), &CheckOptions::default());
    assert_eq!(c.status, Status::Pass, "{c:?}");
    assert_eq!(c.figures.iter().filter(|f| f.figure.starts_with("test_data_set_")).count(), 2);
    // After a change to the weights, the runtime's own data set catches it too.
    perturb(&dir.path().join("model.onnx"), 1.03);
    let c = check_model(dir.path(), &CheckOptions::default());
    assert!(c.figures.iter().any(|f| f.figure == "test_data_set_1" && !f.pass), "{c:?}");
    let empty = tempfile::tempdir().unwrap();
    std::fs::copy(dir.path().join("model.onnx"), empty.path().join("model.onnx")).unwrap();
    let err =
        bless(empty.path(), &BlessSpec { tasks: Some(2), data_set: true, ..Default::default() })
            .unwrap_err()
            .to_string();
    assert!(err.contains("test_data_set_0"), "{err}");
    assert!(!empty.path().join("eval.json").exists(), "nothing written on an error");
}

#[test]
fn slightly_changed_weights_regress_and_the_figure_is_named() {
    let dir = blessed_copy();
    perturb(&dir.path().join("model.onnx"), 1.03);
    let c = check_model(dir.path(), &CheckOptions::default());
    assert_eq!(c.status, Status::Regressed, "{c:?}");
    let failed: Vec<&str> =
        c.figures.iter().filter(|f| !f.pass).map(|f| f.figure.as_str()).collect();
    assert!(failed.contains(&"test_data_set_0") && failed.contains(&"one_shot"), "{failed:?}");
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("REGRESSED") && out.contains("one_shot"), "{out}");
    // A tolerance on the command line wide enough for the eval figures still
    // leaves the data set's, which is fixed at 1e-4.
    let (code, _) =
        run_check(&[dir.path()], &["--tolerance", "0.001", "--curve-tolerance", "0.001"]);
    assert_eq!(code, Some(1));
}

#[test]
fn an_eval_json_edited_to_a_better_number_regresses() {
    let dir = blessed_copy();
    let path = dir.path().join("eval.json");
    let mut eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let better = eval["rows"][0]["one_shot"]["mean"].as_f64().unwrap() * 0.9;
    eval["rows"][0]["one_shot"]["mean"] = better.into();
    std::fs::write(&path, serde_json::to_string(&eval).unwrap()).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(1), "{out}");
    assert!(out.lines().any(|l| l.starts_with("REGRESSED") && l.contains("one_shot:")), "{out}");
}

#[test]
fn missing_truncated_or_newer_inputs_are_bad_input() {
    let empty = tempfile::tempdir().unwrap();
    let (code, out) = run_check(&[empty.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("holds no model.onnx"), "{out}");

    let dir = blessed_copy();
    std::fs::remove_dir_all(dir.path().join("test_data_set_0")).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("holds no backend-test data set"), "{out}");

    let dir = blessed_copy();
    let pb = dir.path().join("test_data_set_0/input_0.pb");
    let bytes = std::fs::read(&pb).unwrap();
    std::fs::write(&pb, &bytes[..bytes.len() / 2]).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("input_0.pb"), "{out}");

    let dir = blessed_copy();
    let path = dir.path().join("eval.json");
    let mut eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    eval["format_version"] = 99.into();
    std::fs::write(&path, serde_json::to_string(&eval).unwrap()).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("format_version 99"), "{out}");

    std::fs::write(&path, "{\"split\": \"test\", \"tas").unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("eval.json is not valid JSON"), "{out}");
}

#[test]
fn the_json_output_names_every_model_and_figure() {
    let (good, bad) = (blessed_copy(), tempfile::tempdir().unwrap());
    let (code, out) = run_check(&[good.path(), bad.path()], &["--json"]);
    assert_eq!(code, Some(2), "bad input wins over a pass: {out}");
    let json_start = out.find('{').unwrap();
    let json_end = out.rfind('}').unwrap();
    let v: serde_json::Value = serde_json::from_str(&out[json_start..=json_end]).unwrap();
    assert_eq!(
        (
            v["passed"].as_u64(),
            v["regressed"].as_u64(),
            v["bad_input"].as_u64(),
            v["skipped"].as_u64()
        ),
        (Some(1), Some(0), Some(1), Some(0))
    );
    let models = v["models"].as_array().unwrap();
    assert_eq!(models[0]["status"], "pass");
    assert_eq!(models[0]["kind"], "icrl-policy");
    assert_eq!(models[1]["status"], "bad-input");
    assert!(models[1]["message"].as_str().unwrap().contains("model.onnx"));
    for f in models[0]["figures"].as_array().unwrap() {
        for key in ["figure", "now", "recorded", "tolerance", "pass"] {
            assert!(f.get(key).is_some(), "{key} missing in {f}");
        }
    }
}

#[test]
fn malformed_or_loose_tolerances_are_bad_input() {
    let dir = blessed_copy();
    let path = dir.path().join("eval.json");
    let good = std::fs::read_to_string(&path).unwrap();
    let base: serde_json::Value = serde_json::from_str(&good).unwrap();
    let max = icrl_runtime::report::check::MAX_TOLERANCE;
    for (field, value) in [
        ("tolerance", serde_json::json!("2e-5")),
        ("tolerance", serde_json::json!(-1e-6)),
        ("tolerance", serde_json::json!(max * 2.0)),
        ("curve_tolerance", serde_json::json!([1])),
        ("curve_tolerance", serde_json::json!(0.5)),
        ("format_version", serde_json::json!("one")),
    ] {
        let mut eval = base.clone();
        eval[field] = value.clone();
        std::fs::write(&path, serde_json::to_string(&eval).unwrap()).unwrap();
        let c = check_model(dir.path(), &CheckOptions::default());
        assert_eq!(c.status, Status::BadInput, "{field} = {value}: {c:?}");
        assert!(c.message.as_deref().unwrap_or("").contains(field), "{field}: {c:?}");
    }
    std::fs::write(&path, &good).unwrap();
    // The same limits on the command line, and in bless.
    for args in [["--tolerance=-1"], ["--tolerance=NaN"], ["--curve-tolerance=0.01"]] {
        let (code, out) = run_check(&[dir.path()], &args);
        assert_eq!(code, Some(2), "{args:?}: {out}");
        assert!(out.contains("a tolerance must be finite"), "{out}");
    }
    let err =
        bless(dir.path(), &BlessSpec { tasks: Some(2), tolerance: 0.1, ..Default::default() })
            .unwrap_err();
    assert!(err.to_string().contains("at most"), "{err}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), good, "nothing written on an error");
}

#[test]
fn a_skipped_model_is_not_a_pass() {
    let dir = blessed_copy();
    let path = dir.path().join("eval.json");
    let mut eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    // Recorded on Omniglot: without OMNIGLOT_DIR its figures cannot be re-run.
    eval["source"] = "omniglot".into();
    std::fs::write(&path, serde_json::to_string(&eval).unwrap()).unwrap();
    let run = |extra: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_icrl-run"))
            .arg("check")
            .arg(dir.path())
            .args(extra)
            .env_remove("OMNIGLOT_DIR")
            .output()
            .unwrap();
        (
            out.status.code(),
            format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ),
        )
    };
    let (code, out) = run(&[]);
    assert_eq!(code, Some(3), "{out}");
    assert!(out.contains("0 passed, 0 regressed, 0 bad input, 1 skipped"), "{out}");
    assert!(out.contains("--allow-skips"), "{out}");
    let (code, out) = run(&["--allow-skips"]);
    assert_eq!(code, Some(0), "{out}");
}

#[test]
fn a_recorded_attempts_curve_is_replayed_attempt_by_attempt() {
    let dir = blessed_copy();
    // Re-bless with the curve over two attempts (what the default model's context holds).
    bless(dir.path(), &BlessSpec { tasks: Some(20), attempts: 2, ..Default::default() }).unwrap();
    let c = check_model(dir.path(), &CheckOptions::default());
    assert_eq!(c.status, Status::Pass, "{c:?}");
    let names: Vec<&str> = c.figures.iter().map(|f| f.figure.as_str()).collect();
    assert!(names.ends_with(&["attempt_1", "attempt_2"]), "{names:?}");
    // Attempt 1 is the zero-shot rollout of the same tasks.
    let zero = c.figures.iter().find(|f| f.figure == "zero_shot").unwrap().now;
    assert!((c.figures[names.len() - 2].now - zero).abs() < 1e-12);
    // An attempt edited to a better number regresses, named.
    let path = dir.path().join("eval.json");
    let mut eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let better = eval["attempts"][0]["distance"][1]["mean"].as_f64().unwrap() * 0.9;
    eval["attempts"][0]["distance"][1]["mean"] = better.into();
    std::fs::write(&path, serde_json::to_string(&eval).unwrap()).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(1), "{out}");
    assert!(out.lines().any(|l| l.starts_with("REGRESSED") && l.contains("attempt_2")), "{out}");
    // A curve with no attempt is bad input, not a pass.
    eval["attempts"][0]["distance"] = serde_json::json!([]);
    std::fs::write(&path, serde_json::to_string(&eval).unwrap()).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
}

#[test]
fn unchecked_outputs_odd_data_sets_and_unknown_keys_are_bad_input_not_a_pass() {
    // A deleted output leaves that output unchecked.
    let dir = blessed_copy();
    let set = dir.path().join("test_data_set_0");
    let last = std::fs::read_dir(&set)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("output_"))
        .max()
        .unwrap();
    std::fs::remove_file(&last).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("unchecked"), "{out}");
    // A data set that is a plain file, or a link that loops.
    let dir = blessed_copy();
    std::fs::write(dir.path().join("test_data_set_1"), b"not a folder").unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("test_data_set_1 is not a folder"), "{out}");
    let dir = blessed_copy();
    let link = dir.path().join("test_data_set_2");
    std::os::unix::fs::symlink(&link, &link).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    // A misspelled gate key.
    let dir = blessed_copy();
    let path = dir.path().join("eval.json");
    let mut eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    eval["tolerance_typo"] = 0.5.into();
    std::fs::write(&path, serde_json::to_string(&eval).unwrap()).unwrap();
    let (code, out) = run_check(&[dir.path()], &[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("unknown key(s) tolerance_typo"), "{out}");
    // Bad input after the model loaded: the sealed file is still reported sealed.
    assert!(!out.contains("carries no integrity seal"), "{out}");
    let c = check_model(dir.path(), &CheckOptions::default());
    assert_eq!(c.status, Status::BadInput);
    assert!(c.sealed, "{c:?}");
}
