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
    let out = icrl_env()
        .args(["demo", "--split", "test", "--index", "2", "--seed", "4", "--out"])
        .arg(&demo)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let parsed = icrl_env::DemoFile::read(&demo).unwrap();
    assert_eq!(parsed.horizon, 50);

    let png = dir.path().join("demo.png");
    let out =
        icrl_env().args(["render", "--demo"]).arg(&demo).arg("--out").arg(&png).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let img = image::open(&png).unwrap().to_rgb8();
    // Three panels under their titles, a caption and the stroke-colour legend below.
    assert_eq!(img.width(), 3 * 256 + 16);
    assert!(img.height() > 256 + 3 * 20, "{}", img.height());
    let dark_in_rows = |y0: u32, y1: u32| {
        (y0..y1)
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 80))
            .count()
    };
    assert!(dark_in_rows(0, 20) > 100, "the title row has text");
    assert!(dark_in_rows(img.height() - 60, img.height()) > 100, "the caption rows have text");

    let out =
        icrl_env().args(["baselines", "--n", "16", "--tasks", "20", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    let get = |policy: &str, split: &str, ep: &str| {
        rows.iter().find(|r| r["policy"] == policy && r["split"] == split).unwrap()[ep]["mean"]
            .as_f64()
            .unwrap()
    };
    assert_eq!(get("expert", "test", "one_shot"), 0.0);
    assert!(get("copy", "test", "one_shot") < 0.01);
    // F-PS memorises 16 training tasks: perfect on them, no better than the mean on held-out ones.
    assert!(get("F-PS", "train", "zero_shot") < 0.01);
    assert!(get("F-PS", "test", "one_shot") > 0.1);
    assert!(rows.iter().any(|r| r["policy"] == "copy" && r["zero_shot"].is_null()));
    // The drawing-order oracles know the ink: far better than the mean, and
    // searching by reward better than the blind median.
    assert!(get("order-blind", "test", "one_shot") < get("mean", "test", "one_shot"));
    assert!(get("order-search", "test", "one_shot") < get("order-blind", "test", "one_shot"));
}

#[test]
fn bad_input_exits_2_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"format\": \"icrl-demo\", \"version\": 9}").unwrap();
    let out = icrl_env()
        .args(["render", "--demo"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("x.png"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unsupported version 9"));
    assert!(!dir.path().join("x.png").exists());

    let out = icrl_env().args(["stats", "--data", "/nonexistent/omniglot"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/omniglot"));

    let out = icrl_env().args(["baselines", "--n", "0"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));

    // A missing input file is bad input (exit 2), as in every binary of the project.
    for args in [
        &["render", "--demo", "/nonexistent/demo.json", "--out"][..],
        &["demo", "--strokes", "/nonexistent/a.json", "--out"][..],
    ] {
        let out = icrl_env().args(args).arg(dir.path().join("y.json")).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("/nonexistent/"), "{args:?}: {err}");
    }
}

#[test]
fn stats_reports_the_omniglot_counts() {
    if icrl_test_support::test_input::omniglot_dir("the stats check").is_none() {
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

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/drawings").join(name)
}

#[test]
fn a_users_stroke_file_svg_or_json_becomes_a_demo() {
    let dir = tempfile::tempdir().unwrap();
    let write = |strokes: &str, extra: &[&str]| {
        let out_path = dir.path().join(format!("{strokes}.json"));
        let out = icrl_env()
            .args(["demo", "--strokes"])
            .arg(fixture(strokes))
            .args(extra)
            .arg("--out")
            .arg(&out_path)
            .output()
            .unwrap();
        assert!(out.status.success(), "{strokes}: {}", String::from_utf8_lossy(&out.stderr));
        icrl_env::DemoFile::read(&out_path).unwrap()
    };
    let spec = ["--dynamics", "rotation=20,zoom=1.1,shift=0.02:0", "--seed", "5"];
    let from_txt = write("a.txt", &spec);
    let from_svg = write("a.svg", &spec);
    // The same letter typed as a stroke file and as an SVG (y flipped, moved by a
    // group transform) is the same task.
    assert_eq!(from_txt.query.target, from_svg.query.target);
    assert_eq!(from_txt.demonstration.actions, from_svg.demonstration.actions);
    assert!((from_txt.query.dynamics.rotation - 20f32.to_radians()).abs() < 1e-6);
    let target = from_txt.query.target.as_ref().unwrap();
    assert_eq!(target.points.len(), 50);
    assert_eq!(target.lifts.iter().filter(|&&l| l).count(), 2, "two strokes");
    // Normalised like an Omniglot drawing: the longer side (the height) spans 0.6,
    // centred; the feet are kept exactly, the apex to within one resampling step.
    let ys: Vec<f32> = target.points.iter().map(|p| p[1]).collect();
    let (lo, hi) = ys.iter().fold((f32::MAX, f32::MIN), |(l, h), &y| (l.min(y), h.max(y)));
    assert!((hi - 0.8).abs() < 1e-5 && (0.2..0.23).contains(&lo), "{lo}..{hi}");

    // Another drawing as the query, under the same dynamics; dynamics drawn from the seed.
    let cross =
        write("x.json", &["--query-strokes", fixture("s.svg").to_str().unwrap(), "--seed", "7"]);
    assert_ne!(cross.query.target.as_ref().unwrap().points, cross.demonstration.pens);
    assert_eq!(
        cross.query.target.as_ref().unwrap().lifts.iter().filter(|&&l| l).count(),
        1,
        "the S is one stroke"
    );
    let again =
        write("x.json", &["--query-strokes", fixture("s.svg").to_str().unwrap(), "--seed", "7"]);
    assert_eq!(cross, again, "same seed, same demo");
}

#[test]
fn bad_drawings_exit_2_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text, needle) in [
        ("empty.json", "[]", "empty"),
        ("point.txt", "START\n5,-5,0\nBREAK\n", "single point"),
        ("junk.dat", "hello world", "nothing parseable"),
        (
            "nan.svg",
            r#"<svg xmlns="http://www.w3.org/2000/svg"><polyline points="0,0 NaN,1"/></svg>"#,
            "not a finite number",
        ),
        ("huge.json", "[[[0, 0], [1e200, 1]]]", "absurdly large"),
        (
            "arc.svg",
            r#"<svg xmlns="http://www.w3.org/2000/svg"><path d="M0 0 A 5 5 0 0 1 9 9"/></svg>"#,
            "arcs",
        ),
        ("bad.txt", "START\n1,2\nBREAK\n", "line 2"),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let out_path = dir.path().join("d.json");
        let out = icrl_env()
            .args(["demo", "--strokes"])
            .arg(&path)
            .arg("--out")
            .arg(&out_path)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(needle) && err.contains(name), "{name}: {err}");
        assert!(!out_path.exists(), "{name}: nothing is written");
    }
    let out = icrl_env()
        .args(["demo", "--strokes"])
        .arg(fixture("a.txt"))
        .args(["--dynamics", "zoom=-1", "--out"])
        .arg(dir.path().join("d.json"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("zoom must be positive"));
}
