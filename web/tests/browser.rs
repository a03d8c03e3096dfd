//! The web page in a real browser: web/tests/page.mjs drives web/index.html
//! in headless Chromium (draws by pointer events, sets the dynamics, writes,
//! opens a damaged model), and the page's actions must equal the native
//! runtime's for the same drawing and dynamics within 1e-4, as must its
//! rollout of examples/demo.json.
//!
//! Needs web/pkg/icrl_web.wasm (web/build.sh), Chromium and playwright-core
//! (web/node_modules; .ci/run installs both). Where CI is set, a missing
//! browser fails the test; elsewhere it skips with a notice.

use std::path::{Path, PathBuf};
use std::process::Command;

use icrl_web::{write, WriteRequest};

const WEB: &str = env!("CARGO_MANIFEST_DIR");

fn chromium() -> PathBuf {
    std::env::var_os("CHROMIUM").map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from)
}

/// Whether the browser, node and playwright-core are here; `false` (with a
/// notice) only outside CI.
fn browser_available() -> bool {
    let missing: Vec<String> = [
        (chromium(), "Chromium (apt-get install chromium)"),
        (Path::new(WEB).join("node_modules/playwright-core"), "playwright-core (cd web && npm ci)"),
    ]
    .into_iter()
    .filter(|(p, _)| !p.exists())
    .map(|(_, what)| what.to_string())
    .chain(Command::new("node").arg("--version").output().is_err().then(|| "node".to_string()))
    .collect();
    if missing.is_empty() {
        return true;
    }
    icrl_test_support::test_input::missing("the browser test", &format!("missing {missing:?}"));
    false
}

/// The page's attempts replayed natively, each step given the page's own
/// history (its executed actions, their pens and rewards): the native
/// action at every step must equal the page's within 1e-4. Closed loop, a
/// difference in the last float digit compounds over the 200 steps of four
/// attempts; given the same history, each step is one computation. Returns
/// the distance of each of the page's attempts as the native environment
/// scores its actions.
fn assert_attempts_step_for_step(
    page_run: &serde_json::Value,
    request: &WriteRequest,
    what: &str,
) -> Vec<f64> {
    use icrl_env::Policy;
    let attempts_model = icrl_runtime::attempts_policy().unwrap();
    let (demo, _) = icrl_web::page_run::demo_of(&attempts_model, request).unwrap();
    let mut session = attempts_model.session();
    session.reset().unwrap();
    let mut distances = Vec::new();
    for (k, attempt) in page_run["attempts"].as_array().unwrap().iter().enumerate() {
        let page: Vec<[f32; 3]> = serde_json::from_value(attempt["actions"].clone()).unwrap();
        let mut world = icrl_runtime::demo_rollout::QueryWorld::new(&demo).unwrap();
        session.begin_episode(&demo.query_goal()).unwrap();
        let mut obs = icrl_env::Observation::default();
        let mut reward_sum = 0.0f64;
        for (t, p) in page.iter().enumerate() {
            let n = session.act(&obs).unwrap().to_array();
            for i in 0..3 {
                assert!(
                    (p[i] - n[i]).abs() <= 1e-4,
                    "{what} attempt {} step {t}, same history: page {p:?}, native {n:?}",
                    k + 1
                );
            }
            obs = world.step(&icrl_env::Action::from_array(*p)).unwrap();
            reward_sum += f64::from(obs.prev_reward);
        }
        session.end_episode(&obs).unwrap();
        distances.push(-reward_sum / page.len() as f64);
    }
    distances
}

fn assert_close(page: &serde_json::Value, native: &[[f32; 3]], what: &str) {
    let page: Vec<[f32; 3]> = serde_json::from_value(page.clone()).unwrap();
    assert_eq!(page.len(), native.len(), "{what}");
    for (t, (p, n)) in page.iter().zip(native).enumerate() {
        for k in 0..3 {
            assert!((p[k] - n[k]).abs() <= 1e-4, "{what} step {t}: page {p:?}, native {n:?}");
        }
    }
}

#[test]
fn the_page_writes_a_drawing_as_the_native_runtime_does_and_refuses_a_damaged_model() {
    if !browser_available() {
        return;
    }
    let wasm = Path::new(WEB).join("pkg/icrl_web.wasm");
    let sources: Vec<PathBuf> = [
        "web/src",
        "runtime/src",
        "model-file/src",
        "env/src",
        "models/tiny-synthetic",
        "models/tiny-attempts-synthetic",
    ]
    .iter()
    .map(|d| Path::new(WEB).join("..").join(d))
    .collect();
    let sources: Vec<&Path> = sources.iter().map(PathBuf::as_path).collect();
    assert!(
        icrl_test_support::freshness::is_fresh(&wasm, &sources).unwrap(),
        "{} is missing or older than its sources: run `bash web/build.sh` (tools/test.sh does)",
        wasm.display()
    );

    let dir = tempfile::tempdir().unwrap();
    let mut bytes =
        std::fs::read(Path::new(WEB).join("../models/tiny-synthetic/model.onnx")).unwrap();
    let i = bytes.len() / 2;
    bytes[i] ^= 0x40;
    let damaged = dir.path().join("damaged.onnx");
    std::fs::write(&damaged, bytes).unwrap();
    let out = Command::new("node")
        .arg(Path::new(WEB).join("tests/page.mjs"))
        .arg("--damaged")
        .arg(&damaged)
        .arg("--screenshot")
        .arg(dir.path().join("page.png"))
        .arg("--demo")
        .arg(Path::new(WEB).join("../examples/demo.json"))
        .output()
        .expect("node runs");
    assert!(
        out.status.success(),
        "web/tests/page.mjs: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let page: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert!(page["error"].is_null(), "{}", page["error"]);

    // examples/demo.json, as `icrl-run --demo` rolls it out natively.
    let demo = icrl_env::DemoFile::read(Path::new(WEB).join("../examples/demo.json")).unwrap();
    let policy = icrl_runtime::default_policy().unwrap();
    let native_demo = icrl_runtime::run_demo(&policy, &demo).unwrap();
    assert_close(&page["demo_rollout"]["actions"], &native_demo.actions, "examples/demo.json");

    // The same request, natively.
    let request: WriteRequest = serde_json::from_value(page["request"].clone()).unwrap();
    assert_eq!(request.strokes.as_array().map(Vec::len), Some(2), "two strokes drawn");
    let attempts_model = icrl_runtime::attempts_policy().unwrap();
    let native = write(&policy, &attempts_model, &request).unwrap();
    let run = &page["run"];
    assert_close(&run["one_shot"]["actions"], &native.one_shot.actions, "one-shot");
    assert_close(&run["zero_shot"]["actions"], &native.zero_shot.actions, "zero-shot");
    let d = run["one_shot"]["distance"].as_f64().unwrap();
    assert!(
        (d - native.one_shot.distance).abs() <= 1e-4,
        "{d} against {}",
        native.one_shot.distance
    );
    assert!(native.one_shot.distance < native.zero_shot.distance, "one-shot beats zero-shot");
    assert_eq!(page["one_distance_shown"].as_str(), Some(format!("{d:.3}").as_str()));
    // The attempts row: the shipped attempts model's, as many attempts as
    // its context holds, each step as native given the same history, its
    // closed-loop distances as native's, and its curve falls.
    let attempts = run["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), attempts_model.info().episodes);
    assert_eq!(attempts.len(), native.attempts.len());
    let scored = assert_attempts_step_for_step(run, &request, "the drawing's");
    // Each distance shown is the page's own attempt as the native
    // environment scores its actions, to the three digits shown. Not native's
    // own closed loop: without a demonstration the attempts are chaotic in the
    // last float digit (docs/HARDENING.md), and the page's decoder runs
    // without FMA, so two closed loops can end 0.01 apart.
    let shown: Vec<f64> =
        serde_json::from_value::<Vec<String>>(page["attempt_distances_shown"].clone())
            .unwrap()
            .iter()
            .map(|s| s.parse().unwrap())
            .collect();
    assert_eq!(shown.len(), scored.len(), "a distance shown per attempt");
    for (k, (s, n)) in shown.iter().zip(&scored).enumerate() {
        let own = run["attempts"][k]["distance"].as_f64().unwrap();
        assert!(
            (own - n).abs() <= 1e-5,
            "attempt {}: the page's {own}, scored natively {n}",
            k + 1
        );
        assert!((s - n).abs() <= 5e-4 + 1e-9, "attempt {} shown {s}, scored natively {n}", k + 1);
    }
    assert_eq!(
        run["trained_on_attempts"],
        serde_json::Value::Bool(true),
        "the attempts row is played by a model trained on its own attempts"
    );
    let curve: Vec<f64> = native.attempts.iter().map(|w| w.distance).collect();
    assert!(curve[curve.len() - 1] < curve[0], "the curve falls: {curve:?}");
    // The page opened with an example already written, before anything was drawn.
    let example = &page["example"];
    assert!(example["run"]["attempts"].as_array().is_some_and(|a| a.len() == 4), "{example}");
    let request: WriteRequest = serde_json::from_value(example["request"].clone()).unwrap();
    assert_attempts_step_for_step(&example["run"], &request, "the example's");

    let refused = page["damaged_status"].as_str().unwrap();
    assert!(
        refused.contains("damaged.onnx was not loaded") && refused.contains("refused"),
        "{refused}"
    );
    let after = page["after_damaged_status"].as_str().unwrap();
    assert!(after.starts_with("Written"), "the page still writes after the refusal: {after}");
    assert!(dir.path().join("page.png").exists());
}
