//! The seal rule at every entry point of the runtime: an unsealed file (an
//! export from before sealing) loads with a warning, is refused where the seal
//! is required (`--require-seal`, ICRL_REQUIRE_SEAL=1, [`SealRule::Required`]),
//! and is refused by the regression gate unless `--allow-unsealed`; `seal`
//! seals only a file that replays its own backend-test data sets.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use icrl_runtime::report::check::{bless, check_model, BlessSpec, CheckOptions, Status};
use icrl_runtime::{Error, IcrlPolicy, MamlPolicy, SealRule};
use prost::Message;

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models").join(name)
}

fn demo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/demo.json")
}

fn unsealed(name: &str) -> Vec<u8> {
    let bytes = std::fs::read(shipped(name).join("model.onnx")).unwrap();
    icrl_model_file::integrity::unsealed_body(&bytes).expect("shipped models are sealed").to_vec()
}

/// A model folder holding the shipped default model without its seal, its
/// data set and (when `eval`) an eval.json blessed on 5 tasks.
fn unsealed_folder(eval: bool) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("model.onnx"), unsealed("tiny-synthetic")).unwrap();
    let set = dir.path().join("test_data_set_0");
    std::fs::create_dir(&set).unwrap();
    for entry in std::fs::read_dir(shipped("tiny-synthetic").join("test_data_set_0")).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, set.join(p.file_name().unwrap())).unwrap();
    }
    if eval {
        let spec = BlessSpec { tasks: Some(5), allow_unsealed: true, ..Default::default() };
        bless(dir.path(), &spec).unwrap();
    }
    dir
}

fn icrl_run(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_icrl-run"));
    c.args(args).env_remove(icrl_runtime::seal_rule::REQUIRE_SEAL_ENV);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

#[test]
fn the_library_refuses_unsealed_files_only_under_the_required_rule() {
    for (name, maml) in [("tiny-synthetic", false), ("maml-tiny-synthetic", true)] {
        let body = unsealed(name);
        let (optional, required) = if maml {
            (
                MamlPolicy::from_bytes_with(&body, "old.onnx", SealRule::Optional).map(|_| ()),
                MamlPolicy::from_bytes_with(&body, "old.onnx", SealRule::Required).map(|_| ()),
            )
        } else {
            (
                IcrlPolicy::from_bytes_with(&body, "old.onnx", SealRule::Optional).map(|_| ()),
                IcrlPolicy::from_bytes_with(&body, "old.onnx", SealRule::Required).map(|_| ()),
            )
        };
        assert!(optional.is_ok(), "{name}: {optional:?}");
        let err = required.unwrap_err();
        assert!(matches!(err, Error::Unsealed { .. }) && err.is_bad_input(), "{name}: {err}");
        assert!(err.to_string().contains("old.onnx") && err.to_string().contains("seal"), "{err}");
        // A sealed file loads under either rule.
        let sealed = std::fs::read(shipped(name).join("model.onnx")).unwrap();
        if maml {
            assert!(MamlPolicy::from_bytes_with(&sealed, "m", SealRule::Required).is_ok());
        } else {
            assert!(IcrlPolicy::from_bytes_with(&sealed, "m", SealRule::Required).is_ok());
        }
    }
}

#[test]
fn every_command_warns_on_an_unsealed_file_and_refuses_it_when_told() {
    let dir = unsealed_folder(false);
    let model = dir.path().join("model.onnx");
    let model = model.to_str().unwrap();
    let demo = demo();
    let demo = demo.to_str().unwrap();
    let runs: [&[&str]; 3] = [
        &["--model", model, "--demo", demo],
        &["eval", "--model", model, "--tasks", "2"],
        &["info", model],
    ];
    for args in runs {
        let o = icrl_run(args, &[]);
        assert!(o.status.success(), "{args:?}: {}", text(&o));
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("warning:")
                && text(&o).contains("carries no integrity seal"),
            "{args:?} must warn: {}",
            text(&o)
        );
        for (flag, env) in [(true, None), (false, Some("1")), (false, Some("true"))] {
            let mut a: Vec<&str> = args.to_vec();
            if flag {
                a.push("--require-seal");
            }
            let envs: Vec<(&str, &str)> =
                env.map(|v| (icrl_runtime::seal_rule::REQUIRE_SEAL_ENV, v)).into_iter().collect();
            let o = icrl_run(&a, &envs);
            assert_eq!(o.status.code(), Some(2), "{a:?} {envs:?}: {}", text(&o));
            assert!(text(&o).contains("no integrity seal"), "{}", text(&o));
        }
    }
    let o = icrl_run(&["info", model], &[(icrl_runtime::seal_rule::REQUIRE_SEAL_ENV, "maybe")]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("ICRL_REQUIRE_SEAL=\"maybe\""), "{}", text(&o));
    // The shipped (sealed) model runs under the requirement, without a warning.
    let o = icrl_run(&["--demo", demo, "--require-seal"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!text(&o).contains("warning"), "{}", text(&o));
}

#[test]
fn the_gate_refuses_unsealed_files_unless_allowed() {
    let dir = unsealed_folder(true);
    let c = check_model(dir.path(), &CheckOptions::default());
    assert_eq!(c.status, Status::BadInput, "{c:?}");
    assert!(c.message.as_deref().unwrap_or("").contains("--allow-unsealed"), "{c:?}");
    let allowed = CheckOptions { allow_unsealed: true, ..Default::default() };
    let c = check_model(dir.path(), &allowed);
    assert_eq!(c.status, Status::Pass, "{c:?}");
    assert!(!c.sealed);
    let path = dir.path().to_str().unwrap();
    let o = icrl_run(&["check", path], &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let o = icrl_run(&["check", path, "--allow-unsealed"], &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        text(&o).contains("warning:") && text(&o).contains("no integrity seal"),
        "{}",
        text(&o)
    );
    let o = icrl_run(&["check", path, "--allow-unsealed", "--require-seal"], &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("contradicts"), "{}", text(&o));
    // bless likewise, and refuses before it writes anything.
    let before = std::fs::read(dir.path().join("eval.json")).unwrap();
    let err = bless(dir.path(), &BlessSpec { tasks: Some(2), ..Default::default() }).unwrap_err();
    assert!(err.to_string().contains("--allow-unsealed"), "{err}");
    assert_eq!(std::fs::read(dir.path().join("eval.json")).unwrap(), before);
    let o = icrl_run(&["bless", path, "--tasks", "2"], &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let o = icrl_run(&["bless", path, "--tasks", "2", "--allow-unsealed"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("warning:"), "{}", text(&o));
}

/// Scales every weight of the action head of an unsealed file by `factor`
/// (a damaged file that still loads).
fn damage_weights(onnx: &Path, factor: f32) {
    let mut model = tract_onnx::pb::ModelProto::decode(&std::fs::read(onnx).unwrap()[..]).unwrap();
    for t in model.graph.as_mut().unwrap().initializer.iter_mut() {
        if t.name.starts_with("head") && t.data_type == 1 && !t.raw_data.is_empty() {
            t.raw_data = t
                .raw_data
                .chunks_exact(4)
                .flat_map(|c| (f32::from_le_bytes([c[0], c[1], c[2], c[3]]) * factor).to_le_bytes())
                .collect();
        }
    }
    std::fs::write(onnx, model.encode_to_vec()).unwrap();
}

#[test]
fn seal_seals_only_a_file_that_replays_its_own_data_sets() {
    // An undamaged export: sealed, its bytes otherwise kept, and it then verifies.
    let good = unsealed_folder(false);
    let model = good.path().join("model.onnx");
    let o = icrl_run(&["seal", model.to_str().unwrap()], &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("1 data set(s) replayed"), "{}", text(&o));
    let sealed = std::fs::read(&model).unwrap();
    assert_eq!(
        icrl_model_file::integrity::unsealed_body(&sealed),
        Some(&unsealed("tiny-synthetic")[..])
    );

    // Damaged weights that still load: refused, the file untouched.
    let bad = unsealed_folder(false);
    let model = bad.path().join("model.onnx");
    damage_weights(&model, 1.03);
    let before = std::fs::read(&model).unwrap();
    let o = icrl_run(&["seal", model.to_str().unwrap()], &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("test_data_set_0") && text(&o).contains("not sealed"),
        "{}",
        text(&o)
    );
    assert_eq!(std::fs::read(&model).unwrap(), before, "a refused file is left as it was");

    // No data set beside it: refused unless told.
    let lone = tempfile::tempdir().unwrap();
    let model = lone.path().join("model.onnx");
    std::fs::write(&model, unsealed("tiny-synthetic")).unwrap();
    let o = icrl_run(&["seal", model.to_str().unwrap()], &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--without-data-set"), "{}", text(&o));
    let o = icrl_run(&["seal", model.to_str().unwrap(), "--without-data-set"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(matches!(
        icrl_model_file::integrity::verify(&std::fs::read(&model).unwrap()),
        Ok(icrl_model_file::integrity::Integrity::Verified { .. })
    ));
}
