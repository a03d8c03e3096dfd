//! The runtime on the shipped models: bad files get clear errors, the cached
//! closed loop equals a full recompute, and the CLI's exit codes hold.

use std::path::{Path, PathBuf};
use std::process::Command;

use icrl_env::{DemoFile, EnvConfig, Observation, Policy};
use icrl_runtime::{Error, IcrlPolicy};
use prost::Message;

fn model_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx")
}

fn demo_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/demo.json")
}

#[test]
fn truncated_foreign_newer_and_missing_files_are_clear_errors() {
    let bytes = std::fs::read(model_path()).unwrap();
    let err = IcrlPolicy::from_bytes(&bytes[..bytes.len() / 3], "half.onnx").err().unwrap();
    assert!(
        matches!(err, Error::Damaged { .. }),
        "a truncated sealed file is refused by its seal: {err}"
    );
    assert!(
        err.to_string().contains("half.onnx") && err.to_string().contains("truncated"),
        "{err}"
    );
    let unsealed = icrl_model_file::integrity::unsealed_body(&bytes).unwrap();
    let err = IcrlPolicy::from_bytes(&unsealed[..unsealed.len() / 3], "half.onnx").err().unwrap();
    assert!(
        matches!(err, Error::NotOnnx { .. }),
        "a truncated unsealed file fails to parse: {err}"
    );
    assert!(err.to_string().contains("half.onnx"));
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x10;
    let err = IcrlPolicy::from_bytes(&flipped, "flipped.onnx").err().unwrap();
    assert!(
        matches!(err, Error::Damaged { .. }) && err.to_string().contains("do not match the digest"),
        "{err}"
    );
    let p = IcrlPolicy::from_bytes(unsealed, "old.onnx").unwrap();
    assert_eq!(p.info().digest, None, "an unsealed export loads, without a digest");
    assert_eq!(
        IcrlPolicy::from_bytes(&bytes, "m.onnx").unwrap().info().digest.as_ref().map(String::len),
        Some(64)
    );
    let err =
        IcrlPolicy::from_bytes(b"definitely not protobuf \xff\xff\xff", "junk.onnx").err().unwrap();
    assert!(matches!(err, Error::NotOnnx { .. }), "{err}");
    let err = IcrlPolicy::load("/nonexistent/m.onnx").err().unwrap();
    assert!(err.to_string().contains("/nonexistent/m.onnx"));

    // Edited files are other files: edit the unsealed body (a sealed file re-encoded is refused by its seal).
    let proto = tract_onnx::pb::ModelProto::decode(unsealed).unwrap();
    let edit = |f: &dyn Fn(&mut tract_onnx::pb::ModelProto)| {
        let mut p = proto.clone();
        f(&mut p);
        IcrlPolicy::from_bytes(&p.encode_to_vec(), "edited.onnx")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let foreign = edit(&|p| p.metadata_props.clear());
    assert!(foreign.contains("not an exported ICRL policy"), "{foreign}");
    let newer = edit(&|p| {
        p.metadata_props
            .iter_mut()
            .filter(|e| e.key == "format_version")
            .for_each(|e| e.value = "99".into())
    });
    assert!(newer.contains("newer"), "{newer}");
    let missing = edit(&|p| p.graph.as_mut().unwrap().input.retain(|i| i.name != "token_is_image"));
    assert!(missing.contains("token_is_image"), "{missing}");
}

#[test]
fn the_cached_closed_loop_equals_a_full_recompute() {
    // The whole closed loop of the demo: prefill, then 50 steps of the
    // policy's own actions fed back, once with the KV cache and once
    // recomputing the whole context from scratch at every step.
    let policy = IcrlPolicy::load(model_path()).unwrap();
    let demo = DemoFile::read(demo_path()).unwrap();
    let cached = icrl_runtime::demo_rollout::run_demo_in(policy.session(), &demo).unwrap();
    let full =
        icrl_runtime::demo_rollout::run_demo_in(policy.session_without_cache(), &demo).unwrap();
    assert_eq!(cached.actions.len(), demo.horizon);
    assert_eq!(cached.context_tokens, full.context_tokens);
    for (t, (a, b)) in cached.actions.iter().zip(&full.actions).enumerate() {
        // NaN-aware: a non-finite action on either side fails the step.
        let d = icrl_env::evaluation::nan_safe::max_abs_diff(a, b);
        assert!(d < 1e-4, "step {t}: cached {a:?} vs full recompute {b:?}");
    }
    assert!(cached.actions.iter().flatten().all(|v| v.is_finite()));
}

#[test]
fn a_prefilled_demonstration_equals_token_by_token_decoding() {
    let policy = IcrlPolicy::load(model_path()).unwrap();
    let demo = DemoFile::read(demo_path()).unwrap();
    let (steps, end) = icrl_runtime::demo_rollout::demo_observations(&demo);
    // A: prefill the demonstration in one call; B: token by token.
    let mut a = policy.session();
    a.reset().unwrap();
    a.observe_episode(&demo.demo_goal(), &steps, &end).unwrap();
    let mut b = policy.session();
    b.reset().unwrap();
    b.begin_episode(&demo.demo_goal()).unwrap();
    let mut per_token = Vec::new();
    for o in &steps {
        per_token.push(b.act(o).unwrap());
    }
    b.end_episode(&end).unwrap();
    for s in [&mut a, &mut b] {
        s.begin_episode(&demo.query_goal()).unwrap();
    }
    let mut obs = Observation::default();
    for t in 0..10 {
        let (x, y) = (a.act(&obs).unwrap(), b.act(&obs).unwrap());
        let d = (x.x - y.x).abs().max((x.y - y.y).abs()).max((x.lift - y.lift).abs());
        assert!(d < 1e-4, "step {t}: prefill {x:?} vs incremental {y:?}");
        obs = Observation {
            prev_action: x,
            prev_pen: [x.x, x.y],
            prev_reward: -0.1,
            time: (t + 1) as f32 / 50.0,
        };
    }
    assert_eq!(a.context_len(), 52 + 1 + 10);
    // Nothing about the demonstration's per-token outputs is lost: they are finite.
    assert!(per_token.iter().all(|p| p.is_finite()));
    let _ = EnvConfig::default();
}

fn icrl_run() -> Command {
    Command::new(env!("CARGO_BIN_EXE_icrl-run"))
}

#[test]
fn the_cli_runs_the_shipped_model_and_rejects_bad_input_with_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("out.png");
    let out = icrl_run().arg("--demo").arg(demo_path()).arg("--png").arg(&png).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["actions"].as_array().unwrap().len(), 50);
    assert!(v["distance"].as_f64().unwrap() > 0.0);
    assert!(png.exists());

    let demo = std::fs::read_to_string(demo_path()).unwrap();
    let cases: Vec<(&str, String)> = vec![
        ("truncated", demo[..demo.len() / 2].to_string()),
        ("not json", "{{{".into()),
        ("wrong horizon", {
            let mut v: serde_json::Value = serde_json::from_str(&demo).unwrap();
            v["horizon"] = 40.into();
            v.to_string()
        }),
        ("empty strokes", {
            let mut v: serde_json::Value = serde_json::from_str(&demo).unwrap();
            v["query"]["target"]["points"] = serde_json::json!([]);
            v["query"]["target"]["lifts"] = serde_json::json!([]);
            v.to_string()
        }),
        ("out of range", {
            let mut v: serde_json::Value = serde_json::from_str(&demo).unwrap();
            v["demonstration"]["pens"][0][0] = 1e9.into();
            v.to_string()
        }),
    ];
    for (what, text) in cases {
        let f = dir.path().join("bad.json");
        std::fs::write(&f, text).unwrap();
        let out = icrl_run()
            .arg("--demo")
            .arg(&f)
            .arg("--png")
            .arg(dir.path().join("bad.png"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{what}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(!dir.path().join("bad.png").exists(), "{what}: no output on failure");
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"), "{what}");
    }
    // A well-formed demo whose image size is not the model's.
    let env16 = EnvConfig { image_size: 16, ..EnvConfig::default() };
    let corpus = std::sync::Arc::new(icrl_env::Corpus::synthetic(Default::default(), 50).unwrap());
    let s = icrl_env::TaskSampler::new(
        corpus,
        icrl_env::Split::Test,
        icrl_env::PoolSize::Finite(1),
        0,
        Default::default(),
    )
    .unwrap();
    let t = s.pool().unwrap()[0].clone();
    let small = DemoFile::from_tasks(&[t.clone(), t], &env16, 0, "16 px".into()).unwrap();
    let f = dir.path().join("small.json");
    std::fs::write(&f, small.to_json()).unwrap();
    let out = icrl_run().arg("--demo").arg(&f).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("image size"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let out = icrl_run().args(["info", "/nonexistent.onnx"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = icrl_run().output().unwrap();
    assert_eq!(out.status.code(), Some(2), "no --demo is bad usage");
}

#[test]
fn closeness_to_copy_tracks_the_one_shot_distance() {
    // Copy replays the demonstration, whose actions are the expert's with
    // stroke noise, at every step whatever the state. So at each step the
    // triangle inequality bounds |d(model, copy) - d(model, expert)| by
    // d(copy, expert), and so do the means: the model's distance to copy's
    // actions lies within copy's own one-shot distance of its one-shot
    // distance to the expert's, on the same tasks and demonstrations.
    let policy = IcrlPolicy::load(model_path()).unwrap();
    let spec = icrl_runtime::EvalSpec {
        n: Some(icrl_env::PoolSize::Finite(8)),
        ..icrl_runtime::EvalSpec::new(icrl_env::Split::Test, 12, 5)
    };
    let rows = icrl_runtime::evaluate_policy(&policy, &spec, true).unwrap().rows;
    let one = rows[0].one_shot.unwrap();
    let copy = rows.iter().find(|r| r.policy == "copy").expect("copy is a reference").one_shot;
    let copy = copy.unwrap().mean;
    assert!(copy > 0.0 && copy < 0.01, "copy is the noisy demonstration: {copy}");
    let c = icrl_runtime::policy_eval::closeness(&policy, &spec).unwrap();
    let names: Vec<&str> = c.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, vec!["copy", "F-PS"]);
    assert!(
        (c[0].1.mean - one.mean).abs() <= copy + 1e-6,
        "to copy {} vs one-shot {}: more apart than copy's own distance {copy}",
        c[0].1,
        one
    );
    assert!(
        c[1].1.mean > c[0].1.mean,
        "the N = all model is closer to copy than to an 8-task posterior"
    );
}

#[test]
fn the_gallery_shows_every_model_on_the_same_tasks() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx");
    let models = vec![
        ("a".to_string(), IcrlPolicy::load(&shipped).unwrap()),
        ("b".to_string(), IcrlPolicy::load(&shipped).unwrap()),
    ];
    let spec = icrl_runtime::EvalSpec::new(icrl_env::Split::Test, 2, 5);
    let (g, pic) = icrl_runtime::report::gallery::gallery(&models, &spec, 64).unwrap();
    assert_eq!(
        pic.dimensions(),
        (4 * 64, 24 + 2 * (64 + 24)),
        "demonstration, goal and a column per model; a row per task"
    );
    assert_eq!(g.models, ["a", "b"]);
    assert_eq!(g.distances.len(), 2);
    // The same model on the same tasks writes the same character, and each cell is its demo rollout.
    for row in &g.distances {
        assert_eq!(row[0], row[1]);
        assert!(row[0] > 0.0 && row[0] < 1.0);
    }
    let err = icrl_runtime::report::gallery::gallery(&[], &spec, 64).err().unwrap().to_string();
    assert!(err.contains("at least one model"), "{err}");
    assert_eq!(
        icrl_runtime::report::gallery::default_label(Path::new(
            "runs/sweeps/x/data.n=16,seed=0/checkpoints/step_002000/model.onnx"
        )),
        "data.n=16,seed=0"
    );
    assert_eq!(
        icrl_runtime::report::gallery::default_label(Path::new("models/tiny-synthetic/model.onnx")),
        "tiny-synthetic"
    );
    // The command line writes the PNG and refuses a label count that does not match.
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("g.png");
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_icrl-run"))
            .args(["gallery", "--models"])
            .arg(&shipped)
            .args(["--tasks", "1", "--side", "48", "--png"])
            .arg(&png)
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(image::open(&png).unwrap().to_rgb8().dimensions(), (3 * 48, 24 + 48 + 24));
    let o = run(&["--label", "x", "--label", "y"]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_blanked_goal_image_is_an_extra_row_that_changes_what_the_model_reads() {
    // The row is named after the ablation, and the blank image reaches the
    // model: its figures move (the shipped models barely read the image:
    // docs/RESULTS.md, so by little), while staying a valid evaluation.
    let policy = IcrlPolicy::load(model_path()).unwrap();
    let spec = icrl_runtime::EvalSpec {
        measures: icrl_runtime::EvalMeasures {
            blank_goal: Some(icrl_env::GoalBlanking::All),
            ..Default::default()
        },
        ..icrl_runtime::EvalSpec::new(icrl_env::Split::Test, 16, 5)
    };
    let rows = icrl_runtime::evaluate_policy(&policy, &spec, false).unwrap().rows;
    assert_eq!(rows.len(), 2);
    assert!(rows[1].policy.ends_with("(goal image blanked: all)"), "{}", rows[1].policy);
    let (seen, blind) = (rows[0].one_shot.unwrap(), rows[1].one_shot.unwrap());
    assert_ne!(seen.mean, blind.mean, "the blank image must reach the model");
    assert!(
        blind.mean > 0.0 && blind.mean < 0.2,
        "one-shot without images {blind} (with them {seen})"
    );
}

#[test]
fn the_drawing_order_oracles_are_extra_rows_on_the_same_tasks() {
    // Told the trial's ink and dynamics, the blind median beats the model
    // under `transfer` (it copies the wrong character), and searching by
    // reward beats the median; the model's own row is unchanged.
    let policy = IcrlPolicy::load(model_path()).unwrap();
    let plain = icrl_runtime::EvalSpec {
        pairing: Some(icrl_env::Pairing::Transfer),
        ..icrl_runtime::EvalSpec::new(icrl_env::Split::Test, 12, 5)
    };
    let spec = icrl_runtime::EvalSpec {
        measures: icrl_runtime::EvalMeasures { oracles: true, ..plain.measures.clone() },
        ..plain.clone()
    };
    let rows = icrl_runtime::evaluate_policy(&policy, &spec, false).unwrap().rows;
    let names: Vec<&str> = rows.iter().map(|r| r.policy.as_str()).collect();
    assert_eq!(
        names[1..],
        ["order-blind", "order-mean", "order-demo", "order-search", "order-canonical"]
    );
    assert_eq!(rows[0], icrl_runtime::evaluate_policy(&policy, &plain, false).unwrap().rows[0]);
    let one = |i: usize| rows[i].one_shot.unwrap().mean;
    assert!(
        one(1) < one(0) && one(4) < one(1),
        "model {} blind {} search {}",
        one(0),
        one(1),
        one(4)
    );
}

#[test]
fn an_augmentation_override_redraws_the_held_out_tasks_only() {
    // The shipped model was trained with the standard augmentations. Scored
    // with every augmentation off, its held-out tasks have identity dynamics
    // and the report says so; the training split keeps the trained pool.
    use icrl_env::{AugmentConfig, Dynamics, Split};
    let policy = IcrlPolicy::load(model_path()).unwrap();
    let none = |split| icrl_runtime::EvalSpec {
        augment: Some(AugmentConfig::none()),
        n: Some(icrl_env::PoolSize::Finite(8)),
        ..icrl_runtime::EvalSpec::new(split, 6, 5)
    };
    let held_out = icrl_runtime::policy_eval::task_set(policy.info(), &none(Split::Test)).unwrap();
    assert!(
        held_out.tasks.iter().flatten().all(|t| t.dynamics == Dynamics::default()),
        "every held-out task drawn without augmentations"
    );
    assert_eq!(held_out.env.augment, AugmentConfig::none());
    let trained = icrl_runtime::policy_eval::task_set(
        policy.info(),
        &icrl_runtime::EvalSpec { augment: None, ..none(Split::Test) },
    )
    .unwrap();
    assert!(
        trained.tasks.iter().flatten().any(|t| t.dynamics != Dynamics::default()),
        "by default the model's own augmentations"
    );
    let train = icrl_runtime::policy_eval::task_set(policy.info(), &none(Split::Train)).unwrap();
    assert!(
        train.tasks.iter().flatten().all(|t| t.dynamics != Dynamics::default()),
        "the training pool keeps its dynamics"
    );
    assert_eq!(train.env.augment, AugmentConfig::default());
    let report = icrl_runtime::evaluate_policy(&policy, &none(Split::Test), false).unwrap();
    assert_eq!(report.augment, AugmentConfig::none());
    let one = report.rows[0].one_shot.unwrap().mean;
    assert!(one > 0.0 && one < 0.2, "one-shot on undistorted tasks {one}");
}

#[test]
fn suboptimal_demonstrations_are_played_noisy_and_the_rewards_ablation_reads_a_constant() {
    let policy = IcrlPolicy::load(model_path()).unwrap();
    let spec = icrl_runtime::EvalSpec {
        measures: icrl_runtime::EvalMeasures {
            demo_noise: vec![0.2],
            attempts: 2,
            attempts_reward_ablation: true,
            ..Default::default()
        },
        ..icrl_runtime::EvalSpec::new(icrl_env::Split::Test, 12, 5)
    };
    let r = icrl_runtime::evaluate_policy(&policy, &spec, false).unwrap();
    let s = &r.suboptimal_demos[0];
    // The demonstrator executes the expert's actions plus N(0, 0.2^2 I):
    // E||noise|| = 0.2 sqrt(pi / 2) = 0.2507.
    assert!((s.demonstration.mean - 0.2507).abs() < 0.03, "{s:?}");
    let paired = s.trial.mean - s.demonstration.mean;
    assert!((s.trial_less_demonstration.mean - paired).abs() < 1e-9, "{s:?}");
    assert!((s.replaced_by + s.demonstration.mean as f32).abs() < 1e-5, "{s:?}");
    assert!(s.trial.mean < s.demonstration.mean, "the model smooths the noise: {s:?}");
    assert_ne!(s.trial.mean, s.trial_rewards_replaced.mean, "the constant reaches the model");
    // The attempts ablation: the model's own curve, its rewards replaced by their mean.
    let own = &r.attempts[0];
    let ablated = r.attempts_rewards_replaced.as_ref().unwrap();
    let mean_reward = -(own.means().iter().sum::<f64>() / 2.0);
    assert!(ablated.policy.contains(&format!("{mean_reward:.4}")), "{}", ablated.policy);
    assert_eq!(ablated.distance.len(), 2);
    // Even attempt 1 reads its own earlier steps' rewards.
    assert_ne!(ablated.means(), own.means(), "the constant reaches the model");
    // A level out of range is bad input.
    let bad = icrl_runtime::EvalSpec {
        measures: icrl_runtime::EvalMeasures {
            demo_noise: vec![f32::NAN],
            ..spec.measures.clone()
        },
        ..spec
    };
    assert!(matches!(
        icrl_runtime::evaluate_policy(&policy, &bad, false),
        Err(icrl_runtime::Error::BadInput(_))
    ));
}

#[test]
fn the_shipped_attempts_model_learns_from_its_own_rewards_on_a_demo_query() {
    let policy = icrl_runtime::attempts_policy().unwrap();
    let demo = DemoFile::read(demo_path()).unwrap();
    let out = icrl_runtime::run_attempts(&policy, &demo, 4).unwrap();
    let d: Vec<f64> = out.iter().map(|a| a.distance.unwrap()).collect();
    assert!(d[3] < 0.5 * d[0], "attempt 4 after three of its own: {d:?}");
    // Each attempt's distance is its rewards' mean, and the context grows.
    for (a, w) in out.iter().zip(out.iter().skip(1)) {
        let r = a.rewards.as_ref().unwrap();
        assert!(
            (a.distance.unwrap() + r.iter().map(|&v| v as f64).sum::<f64>() / 50.0).abs() < 1e-9
        );
        assert!(w.context_tokens > a.context_tokens);
    }
    // More attempts than its context holds, or none, are refused; so is a
    // query without a known drawing (no rewards to learn from).
    for n in [0, 5] {
        let err = icrl_runtime::run_attempts(&policy, &demo, n).unwrap_err().to_string();
        assert!(err.contains("holds 1 to 4 episodes"), "{err}");
    }
    let mut blind = demo.clone();
    blind.query.target = None;
    let err = icrl_runtime::run_attempts(&policy, &blind, 2).unwrap_err().to_string();
    assert!(err.contains("no rewards to learn from"), "{err}");
}
