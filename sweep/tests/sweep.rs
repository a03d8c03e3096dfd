//! The sweep end to end on micro points: run, skip what is finished, resume
//! a killed point from its checkpoint to the same weights, record a failed
//! point while the others go on, refuse bad summaries and held locks, and
//! the command line's exit codes.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{cli, exe, text, write_sweep};
use icrl_sweep::local::{run_all, LocalOptions};
use icrl_sweep::point::lock_path;
use icrl_sweep::summary::{self, Status};
use icrl_sweep::Plan;

fn local(jobs: usize) -> LocalOptions {
    LocalOptions { jobs, threads: Some(1), exe: exe() }
}

#[test]
fn a_micro_sweep_runs_reports_and_then_skips_what_is_finished() {
    let root = tempfile::tempdir().unwrap();
    let file = write_sweep(root.path(), "micro", "[grid]\n\"data.n\" = [8, \"all\"]\n");
    let plan = Plan::load(&file, root.path()).unwrap();
    let report = run_all(&plan, &local(2)).unwrap();
    assert_eq!(report.ran, ["data.n=8", "data.n=all"], "{report:?}");
    assert!(report.failed.is_empty() && report.skipped.is_empty());
    for p in &plan.points {
        let s = summary::read(&plan, p).unwrap().expect("a summary per point");
        assert_eq!(s.status, Status::Done);
        assert_eq!(
            (s.sweep.as_str(), s.id.as_str(), s.steps, s.threads),
            ("micro", p.id.as_str(), 20, 1)
        );
        assert_eq!(s.curve.iter().map(|r| r.step).collect::<Vec<_>>(), [10, 20]);
        for r in &s.curve {
            assert_eq!(
                (r.test_loss_by_episode.len(), r.train_loss_by_episode.len()),
                (2, 2),
                "a teacher-forced loss per episode"
            );
            assert!(r
                .test_loss_by_episode
                .iter()
                .chain(&r.train_loss_by_episode)
                .all(|v| v.is_finite() && *v > 0.0));
        }
        assert_eq!(s.evals.len(), 2);
        let test = s.eval(icrl_env::Split::Test, icrl_env::Pairing::Same).unwrap();
        assert_eq!(test.tasks, 4);
        assert!(test.one_shot.mean.is_finite() && test.zero_shot.mean > 0.0);
        assert!(
            test.reference_one_shot("copy").is_some() && test.reference_one_shot("mean").is_some()
        );
        assert!(test.closeness_copy.is_some());
        // F-PS exists for the finite pool only.
        assert_eq!(test.closeness_fps.is_some(), p.id == "data.n=8");
        let bytes = std::fs::metadata(plan.summary_path(p)).unwrap().len();
        assert!(bytes < 32 * 1024, "a summary stays small: {bytes} bytes");
    }
    // The report: a row per point and split, the figures.
    let (r, files) = icrl_sweep::results::write(&plan).unwrap();
    assert_eq!((r.done, r.rows.len(), r.groups.len()), (2, 4, 4));
    assert!(r.missing.is_empty() && r.failed.is_empty());
    for f in ["summary.csv", "summary.json", "one_shot.png", "curves.png", "losses.png"] {
        assert!(files.iter().any(|p| p.ends_with(f)), "{f} not written: {files:?}");
    }
    let csv = std::fs::read_to_string(plan.results_dir().join("summary.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .starts_with("index,id,status,data.n,split,pairing,tasks,zero_shot"),
        "{csv}"
    );
    // Nothing is run twice.
    let before = std::fs::read(plan.summary_path(&plan.points[0])).unwrap();
    let again = run_all(&plan, &local(2)).unwrap();
    assert_eq!(again.skipped, ["data.n=8", "data.n=all"]);
    assert!(again.ran.is_empty());
    assert_eq!(std::fs::read(plan.summary_path(&plan.points[0])).unwrap(), before);
    // The CLI says the same, exit 0.
    let o = cli(root.path(), &["run", file.to_str().unwrap(), "--index", "1"]);
    assert!(o.status.success() && text(&o).contains("is finished"), "{}", text(&o));
    let o = cli(root.path(), &["plan", file.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("   0  data.n=8") && text(&o).contains("done"), "{}", text(&o));
}

fn weights(dir: &Path) -> std::collections::HashMap<String, candle_core::Tensor> {
    candle_core::safetensors::load(
        dir.join("checkpoints/step_000060/weights.safetensors"),
        &candle_core::Device::Cpu,
    )
    .unwrap()
}

#[test]
fn a_killed_point_resumes_from_its_checkpoint_to_the_same_final_weights() {
    let head = "[[point]]\nid = \"long\"\nset = { steps = 60 }\n";
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (fa, fb) = (write_sweep(a.path(), "resume", head), write_sweep(b.path(), "resume", head));
    let o = cli(a.path(), &["run", fa.to_str().unwrap(), "--index", "0", "--threads", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    // Its stderr is a pipe, as a Slurm log is: plain progress lines, not the
    // local runner's machine lines (one per quarter second of training).
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(!log.contains("@icrl-sweep"), "{log}");
    assert!(log.contains("step 60/60"), "{log}");

    let plan = Plan::load(&fb, b.path()).unwrap();
    let run = plan.run_dir(&plan.points[0]);
    let mut child = std::process::Command::new(exe())
        .args(["run", fb.to_str().unwrap(), "--index", "0", "--threads", "1", "--root"])
        .arg(b.path())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !run.join("latest.json").exists() {
        assert!(t0.elapsed() < Duration::from_secs(300), "no checkpoint within 5 minutes");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the point ended before its first checkpoint was seen"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL: no clean-up runs
    child.wait().unwrap();
    let killed_at = icrl_trainer::train::latest_checkpoint(&run).unwrap().unwrap().step;
    assert!(
        killed_at < 60,
        "killed after the last checkpoint ({killed_at}): the test did not interrupt anything"
    );
    assert!(
        summary::read(&plan, &plan.points[0]).unwrap().is_none(),
        "a killed point has no summary"
    );

    let o = cli(b.path(), &["run", fb.to_str().unwrap(), "--index", "0", "--threads", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    let s = summary::read(&plan, &plan.points[0]).unwrap().unwrap();
    assert_eq!(s.status, Status::Done);
    assert_eq!(
        s.resumed_from,
        Some(killed_at),
        "it resumed from the checkpoint it was killed after"
    );
    assert_eq!(
        s.curve.iter().map(|r| r.step).collect::<Vec<_>>(),
        [10, 20, 30, 40, 50, 60],
        "one record per evaluation, none twice"
    );
    let plan_a = Plan::load(&fa, a.path()).unwrap();
    let (wa, wb) = (weights(&plan_a.run_dir(&plan_a.points[0])), weights(&run));
    assert_eq!(wa.len(), wb.len());
    for (k, ta) in &wa {
        let d: f32 = (ta - &wb[k]).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
        assert!(d < 1e-6, "{k} differs by {d} between the resumed and the uninterrupted run");
    }
}

#[test]
fn a_failing_point_is_recorded_and_the_others_go_on() {
    let root = tempfile::tempdir().unwrap();
    let head = "[[point]]\nid = \"diverges\"\nset = { \"optim.lr\" = 1e6, \"optim.min_lr\" = 1e6, \"optim.grad_clip\" = 0.0, \"eval.every\" = 1 }\n[[point]]\nid = \"fine\"\n";
    let file = write_sweep(root.path(), "fail", head);
    let o = cli(root.path(), &["run", file.to_str().unwrap(), "--jobs", "1", "--threads", "1"]);
    assert_eq!(o.status.code(), Some(1), "some point failed: exit 1\n{}", text(&o));
    let plan = Plan::load(&file, root.path()).unwrap();
    let bad = summary::read(&plan, &plan.points[0]).unwrap().unwrap();
    assert_eq!(bad.status, Status::Failed);
    let error = bad.error.unwrap();
    // The divergence shows as a non-finite loss, or as an export whose outputs overflow.
    assert!(error.contains("finite") || error.contains("differs from candle by inf"), "{error}");
    let good = summary::read(&plan, &plan.points[1]).unwrap().unwrap();
    assert_eq!(good.status, Status::Done);
    // The report lists the failure, not drops it.
    let (r, _) = icrl_sweep::results::write(&plan).unwrap();
    assert_eq!(r.failed.len(), 1);
    assert_eq!(r.failed[0].0, "diverges");
    assert!(r.rows.iter().any(|row| row.id == "diverges" && row.status == "failed"));
}

#[test]
fn bad_summaries_stop_the_run_and_are_left_untouched() {
    let root = tempfile::tempdir().unwrap();
    let file = write_sweep(root.path(), "guard", "[grid]\nseed = [0, 1]\n");
    let plan = Plan::load(&file, root.path()).unwrap();
    let path = plan.summary_path(&plan.points[1]);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    for (content, says) in [
        (&b"{\"format\": \"icrl-sweep-point\", \"vers"[..], "not a complete JSON file"),
        (br#"{"format": "something-else"}"#, "not an icrl-sweep point summary"),
        (br#"{"format": "icrl-sweep-point", "version": 99}"#, "version 99"),
        (br#"{"format": "icrl-sweep-point", "version": 1, "x": NaN}"#, "holds NaN or an infinity"),
    ] {
        std::fs::write(&path, content).unwrap();
        let err = run_all(&plan, &local(1)).unwrap_err().to_string();
        assert!(err.contains(says) && err.contains("seed=1.json"), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), content, "the file is left as it was");
        let o = cli(root.path(), &["run", file.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(!plan.run_dir(&plan.points[0]).exists(), "nothing ran");
    }
    // A folder, or a link that loops, where the summary should be: unreadable, not missing.
    std::fs::remove_file(&path).unwrap();
    std::fs::create_dir(&path).unwrap();
    let o = cli(root.path(), &["run", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("cannot be read as a file"), "{}", text(&o));
    std::fs::remove_dir(&path).unwrap();
    std::os::unix::fs::symlink(&path, &path).unwrap();
    let err = run_all(&plan, &local(1)).unwrap_err().to_string();
    assert!(err.contains("cannot be read as a file"), "a looping link: {err}");
    std::fs::remove_file(&path).unwrap();
    // Another sweep's summary, complete and valid.
    let mut s = icrl_sweep::point::failed_summary(&plan, &plan.points[1], 1, "x");
    s.sweep = "other".into();
    std::fs::write(&path, s.to_json()).unwrap();
    let err = run_all(&plan, &local(1)).unwrap_err().to_string();
    assert!(err.contains("belongs to sweep \"other\""), "{err}");
    // Edited overrides.
    s.sweep = "guard".into();
    s.overrides = vec!["seed = 7".into()];
    std::fs::write(&path, s.to_json()).unwrap();
    let err = run_all(&plan, &local(1)).unwrap_err().to_string();
    assert!(err.contains("overrides"), "{err}");
    // A figure no evaluation can give: a negative distance over no tasks.
    let mut v: serde_json::Value = serde_json::from_str(&s.to_json()).unwrap();
    v["overrides"] = serde_json::json!(icrl_sweep::summary::override_lines(&plan.points[1]));
    v["evals"] = serde_json::json!([{
        "split": "test", "pairing": "same", "tasks": 0, "seed": 1,
        "zero_shot": {"mean": -1.0, "half_width": 0.0, "n": 0},
        "one_shot": {"mean": 0.1, "half_width": 0.0, "n": 0},
        "one_shot_by_step": [], "references": []
    }]);
    std::fs::write(&path, v.to_string()).unwrap();
    let err = run_all(&plan, &local(1)).unwrap_err().to_string();
    assert!(err.contains("tasks: 0"), "{err}");
}

#[test]
fn a_point_held_by_another_process_is_not_run_twice() {
    let root = tempfile::tempdir().unwrap();
    let file = write_sweep(root.path(), "locked", "[grid]\nseed = [0]\n");
    let plan = Plan::load(&file, root.path()).unwrap();
    let _held =
        icrl_sweep::lock::PointLock::acquire(&lock_path(&plan, &plan.points[0]), "seed=0").unwrap();
    let o = cli(root.path(), &["run", file.to_str().unwrap(), "--index", "0"]);
    assert_eq!(o.status.code(), Some(icrl_sweep::local::EXIT_BUSY), "{}", text(&o));
    assert!(
        text(&o).contains("being run by another process")
            && text(&o).contains(&format!("pid {}", std::process::id())),
        "{}",
        text(&o)
    );
    assert!(summary::read(&plan, &plan.points[0]).unwrap().is_none());
    let report = run_all(&plan, &local(1)).unwrap();
    assert_eq!(report.busy, ["seed=0"]);
    assert!(
        summary::read(&plan, &plan.points[0]).unwrap().is_none(),
        "a busy point gets no failure record"
    );
}

#[test]
fn the_command_line_rejects_bad_sweeps_with_exit_2() {
    let root = tempfile::tempdir().unwrap();
    let bad_key = write_sweep(root.path(), "badkey", "[grid]\n\"model.n_layr\" = [1]\n");
    let o = cli(root.path(), &["plan", bad_key.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("model.n_layr"), "{}", text(&o));
    let big = write_sweep(root.path(), "big", "max_points = 2\n[grid]\nseed = [0, 1, 2]\n");
    let o = cli(root.path(), &["run", big.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("--yes"), "{}", text(&o));
    let o = cli(root.path(), &["run", big.to_str().unwrap(), "--index", "3"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("no point 3"), "{}", text(&o));
    let o = cli(root.path(), &["plan", "/nonexistent/sweep.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("/nonexistent/sweep.toml"), "{}", text(&o));
}

#[test]
fn an_evaluation_augmentation_override_is_recorded_for_the_held_out_split() {
    let root = tempfile::tempdir().unwrap();
    let none = "[eval.augment]\nimage_noise = 0.0\nstroke_noise = 0.0\nshift_px = 0.0\nzoom = 0.0\nrotation_deg = 0.0\nshear = 0.0\n";
    let file = write_sweep(root.path(), "augmented", &format!("[grid]\nseed = [0]\n{none}"));
    let plan = Plan::load(&file, root.path()).unwrap();
    assert_eq!(plan.sweep.eval.augment, Some(icrl_env::AugmentConfig::none()));
    run_all(&plan, &local(1)).unwrap();
    let s = summary::read(&plan, &plan.points[0]).unwrap().expect("a summary");
    assert_eq!(
        s.eval(icrl_env::Split::Test, icrl_env::Pairing::Same).unwrap().augment,
        Some(icrl_env::AugmentConfig::none())
    );
    assert_eq!(
        s.eval(icrl_env::Split::Train, icrl_env::Pairing::Same).unwrap().augment,
        None,
        "the training split keeps the trained augmentations"
    );
}

#[test]
fn every_committed_sweep_file_plans() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut seen = 0;
    for entry in std::fs::read_dir(root.join("sweeps")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            if std::fs::read_to_string(&path).unwrap().contains("\"omniglot\"")
                && icrl_test_support::test_input::omniglot_dir(&path.display().to_string())
                    .is_none()
            {
                continue;
            }
            let plan =
                Plan::load(&path, &root).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!plan.points.is_empty(), "{}", path.display());
            seen += 1;
        }
    }
    assert!(
        seen >= 10,
        "found {seen} sweep files (those reading Omniglot are skipped without OMNIGLOT_DIR)"
    );
    let augment = Plan::load(&root.join("sweeps/augment-synthetic.toml"), &root).unwrap();
    assert_eq!(augment.points.len(), 48); // 8 removals x 2 N x 3 seeds
    assert_eq!(augment.sweep.eval.augment, Some(icrl_env::AugmentConfig::default()));
}

#[test]
fn a_model_given_the_true_dynamics_trains_exports_and_runs_only_where_the_task_is_known() {
    // The ceiling reference (model.dynamics_input): training exports a file
    // whose encoder reads `dynamics` (the export check runs tract and
    // candle-onnx on it), the runtime scores it with each task's dynamics
    // through observe_task, the dynamics reach the embedding, and without
    // them it refuses with a message that says why.
    let root = tempfile::tempdir().unwrap();
    let file = write_sweep(root.path(), "ceiling", "points_mode = \"cross\"\n[grid]\nseed = [0]\n[[point]]\nid = \"dyn\"\nset = { \"model.dynamics_input\" = true, \"data.sequence.pairing\" = \"transfer\" }\n");
    let plan = Plan::load(&file, root.path()).unwrap();
    assert_eq!(plan.points.len(), 1);
    let report = run_all(&plan, &local(1)).unwrap();
    assert!(report.failed.is_empty(), "{report:?}");
    let s = summary::read(&plan, &plan.points[0]).unwrap().expect("a summary");
    let test = s.eval(icrl_env::Split::Test, icrl_env::Pairing::Same).unwrap();
    assert!(test.one_shot.mean.is_finite() && test.one_shot.mean > 0.0);
    let latest =
        icrl_trainer::train::latest_checkpoint(&plan.run_dir(&plan.points[0])).unwrap().unwrap();
    let policy = icrl_runtime::IcrlPolicy::load(latest.dir.join("model.onnx")).unwrap();
    assert!(policy.info().reads_dynamics());
    let goal = icrl_env::GoalImage {
        size: policy.info().image_size,
        pixels: vec![0.0; policy.info().image_size.pow(2)],
    };
    let err = policy.encode(&goal).unwrap_err().to_string();
    assert!(err.contains("reads the true dynamics"), "{err}");
    let turned = icrl_env::Dynamics { rotation: 1.0, ..icrl_env::Dynamics::IDENTITY }.features();
    let (a, b) = (
        policy.encode_with(&goal, Some(&icrl_env::Dynamics::IDENTITY.features())).unwrap(),
        policy.encode_with(&goal, Some(&turned)).unwrap(),
    );
    assert!(
        a.iter().zip(&b).any(|(x, y)| (x - y).abs() > 1e-6),
        "the dynamics must reach the image embedding"
    );
    let err = policy
        .encode_with(&goal, Some(&[f32::NAN; icrl_env::DYNAMICS_DIM]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("non-finite"), "{err}");
    // A model without the input ignores dynamics and needs none.
    let shipped = icrl_runtime::IcrlPolicy::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny-synthetic/model.onnx"),
    )
    .unwrap();
    assert!(!shipped.info().reads_dynamics());
    let goal = icrl_env::GoalImage {
        size: shipped.info().image_size,
        pixels: vec![0.0; shipped.info().image_size.pow(2)],
    };
    assert_eq!(shipped.encode(&goal).unwrap(), shipped.encode_with(&goal, Some(&turned)).unwrap());
}
