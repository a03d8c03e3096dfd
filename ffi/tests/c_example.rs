//! examples/c/rollout.c, compiled by the machine's C compiler against the
//! static and the shared library, writes the demo's query with the same
//! actions as the runtime's `run_demo` (what `icrl-run --demo` prints), whole
//! and step by step, within 1e-6.

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// target/<profile>, where cargo puts libicrl.a and libicrl.so. `cargo test`
/// builds only the rlib of a library, so the C libraries come from `cargo
/// build --workspace --lib --tests` (tools/test.sh runs it first, with the
/// features `cargo test --workspace` uses, so nothing is built twice). A
/// missing library, or one older than the sources it is built from, fails.
fn library_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).expect("target/<profile>/deps/<test>");
    let sources: Vec<PathBuf> =
        ["ffi/src", "ffi/include", "runtime/src", "model-file/src", "env/src"]
            .iter()
            .map(|d| Path::new(ROOT).join(d))
            .collect();
    let sources: Vec<&Path> = sources.iter().map(PathBuf::as_path).collect();
    for lib in ["libicrl.a", "libicrl.so"] {
        let path = dir.join(lib);
        assert!(
            icrl_test_support::freshness::is_fresh(&path, &sources).unwrap(),
            "{} is missing or older than its sources: run `cargo build --workspace --lib \
             --tests` first (tools/test.sh does)",
            path.display()
        );
    }
    dir.to_path_buf()
}

fn compiler() -> String {
    std::env::var("CC").unwrap_or_else(|_| "cc".into())
}

fn compile(out: &Path, link: &[String]) {
    let status = Command::new(compiler())
        .arg(format!("{ROOT}/examples/c/rollout.c"))
        .arg(format!("-I{ROOT}/ffi/include"))
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-o"])
        .arg(out)
        .args(link)
        .status()
        .expect("a C compiler (cc) runs");
    assert!(status.success(), "compiling examples/c/rollout.c with {link:?}");
}

/// `(label, t, action)` lines of the example's output.
fn actions(stdout: &str, label: &str) -> Vec<[f32; 3]> {
    stdout
        .lines()
        .filter_map(|l| l.strip_prefix(label).and_then(|r| r.strip_prefix(' ')))
        .map(|r| {
            let v: Vec<f32> = r.split_whitespace().skip(1).map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

fn run(exe: &Path) -> String {
    let out = Command::new(exe)
        .arg(format!("{ROOT}/models/tiny-synthetic/model.onnx"))
        .arg(format!("{ROOT}/examples/demo.json"))
        .env_remove("ICRL_REQUIRE_SEAL")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn check_against_the_runtime(stdout: &str) {
    let policy =
        icrl_runtime::IcrlPolicy::load(format!("{ROOT}/models/tiny-synthetic/model.onnx")).unwrap();
    let demo = icrl_env::DemoFile::read(format!("{ROOT}/examples/demo.json")).unwrap();
    let expected = icrl_runtime::run_demo(&policy, &demo).unwrap();
    for label in ["whole", "step"] {
        let got = actions(stdout, label);
        assert_eq!(got.len(), expected.actions.len(), "{label}: {stdout}");
        for (t, (g, e)) in got.iter().zip(&expected.actions).enumerate() {
            for k in 0..3 {
                let d = (g[k] - e[k]).abs();
                assert!(d <= 1e-6, "{label} step {t}: {g:?} against icrl-run's {e:?}");
            }
        }
    }
    let line = stdout.lines().find(|l| l.starts_with("distance ")).expect("a distance line");
    let distance: f64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!((distance - expected.distance.unwrap()).abs() < 1e-5, "{line}");
}

#[test]
fn the_c_example_matches_the_runtime_linked_statically_and_dynamically() {
    let lib = library_dir();
    let dir = tempfile::tempdir().unwrap();
    let static_lib = lib.join("libicrl.a");
    let exe = dir.path().join("rollout-static");
    compile(
        &exe,
        &[static_lib.display().to_string(), "-lm".into(), "-lpthread".into(), "-ldl".into()],
    );
    check_against_the_runtime(&run(&exe));

    let exe = dir.path().join("rollout-shared");
    let lib_dir = lib.display().to_string();
    compile(&exe, &[format!("-L{lib_dir}"), format!("-Wl,-rpath,{lib_dir}"), "-licrl".into()]);
    check_against_the_runtime(&run(&exe));
}

#[test]
fn the_c_example_reports_a_damaged_model_and_exits_non_zero() {
    let lib = library_dir();
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("rollout");
    let static_lib = lib.join("libicrl.a").display().to_string();
    compile(&exe, &[static_lib, "-lm".into(), "-lpthread".into(), "-ldl".into()]);
    let mut bytes = std::fs::read(format!("{ROOT}/models/tiny-synthetic/model.onnx")).unwrap();
    let i = bytes.len() / 3;
    bytes[i] ^= 1;
    let damaged = dir.path().join("damaged.onnx");
    std::fs::write(&damaged, bytes).unwrap();
    let out = Command::new(&exe)
        .arg(&damaged)
        .arg(format!("{ROOT}/examples/demo.json"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("loading the model") && err.contains("refused"), "{err}");
}
