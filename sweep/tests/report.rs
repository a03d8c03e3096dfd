//! The report on summaries whose figures are known: group means and
//! Student-t intervals computed by hand, missing and failed points listed,
//! one CSV row per point and evaluation.

use icrl_env::{AttemptCurve, Interval, Pairing, Split, SuccessRate};
use icrl_sweep::summary::{self, Evaluation, PointSummary, Reference, Status};
use icrl_sweep::Plan;

fn eval(split: Split, one_shot: f64) -> Evaluation {
    let i = |m: f64| Interval { mean: m, half_width: 0.01, n: 10 };
    Evaluation {
        split,
        pairing: Pairing::Same,
        tasks: 10,
        seed: 7,
        zero_shot: i(0.25),
        one_shot: i(one_shot),
        one_shot_by_step: vec![one_shot; 50],
        references: vec![
            Reference { policy: "copy".into(), zero_shot: None, one_shot: Some(i(0.006)) },
            Reference { policy: "mean".into(), zero_shot: Some(i(0.24)), one_shot: Some(i(0.24)) },
        ],
        closeness_fps: None,
        closeness_copy: Some(i(one_shot / 2.0)),
        one_shot_success: vec![
            SuccessRate { threshold: 0.05, rate: 1.0 - one_shot, low: 0.0, high: 1.0, n: 10 },
            SuccessRate { threshold: 0.1, rate: 1.0, low: 0.7, high: 1.0, n: 10 },
        ],
        one_shot_return: Some(i(-50.0 * one_shot)),
        blank_goal: None,
        augment: None,
        // Attempts: the model falls from 0.25 to `one_shot` over three attempts.
        attempts: vec![
            curve("model", [0.25, (0.25 + one_shot) / 2.0, one_shot]),
            curve("mean", [0.24, 0.24, 0.24]),
        ],
        attempts_explored: Vec::new(),
        attempts_rewards_replaced: None,
        suboptimal_demos: Vec::new(),
        order_free: Vec::new(),
    }
}

fn curve(policy: &str, means: [f64; 3]) -> AttemptCurve {
    let i = |m: f64| Interval { mean: m, half_width: 0.01, n: 10 };
    AttemptCurve {
        policy: policy.into(),
        distance: means.iter().map(|&m| i(m)).collect(),
        success: means
            .iter()
            .map(|&m| {
                vec![SuccessRate { threshold: 0.05, rate: 1.0 - m, low: 0.0, high: 1.0, n: 10 }]
            })
            .collect(),
        per_task: Vec::new(),
    }
}

#[test]
fn groups_average_across_seeds_with_t_intervals_and_list_what_is_missing() {
    let root = tempfile::tempdir().unwrap();
    let file = root.path().join("known.toml");
    std::fs::write(&file, "name = \"known\"\n[grid]\n\"data.n\" = [16, 64]\nseed = [0, 1, 2]\n")
        .unwrap();
    let plan = Plan::load(&file, root.path()).unwrap();
    // data.n=16: seeds one-shot 0.20, 0.30, 0.25 (test) and 0.01, 0.02, 0.03 (train);
    // data.n=64: seeds 0 and 1 done (0.05, 0.07), seed 2 failed.
    let figures =
        [(0, 0.20, 0.01), (1, 0.30, 0.02), (2, 0.25, 0.03), (3, 0.05, 0.04), (4, 0.07, 0.06)];
    for (i, test, train) in figures {
        let p = &plan.points[i];
        let mut s = icrl_sweep::point::failed_summary(&plan, p, 2, "");
        s.status = Status::Done;
        s.error = None;
        s.steps = 100;
        s.train_s = 10.0 * (i + 1) as f64;
        s.evals = vec![eval(Split::Test, test), eval(Split::Train, train)];
        summary::write(&plan, p, &s).unwrap();
    }
    let failed: PointSummary =
        icrl_sweep::point::failed_summary(&plan, &plan.points[5], 2, "out of memory");
    summary::write(&plan, &plan.points[5], &failed).unwrap();

    let (r, files) = icrl_sweep::results::write(&plan).unwrap();
    assert_eq!((r.points, r.done), (6, 5));
    assert_eq!(r.failed, [("data.n=64,seed=2".to_string(), "out of memory".to_string())]);
    assert!(r.missing.is_empty());
    assert_eq!(r.rows.len(), 5 * 2 + 1, "two rows per finished point, one for the failed one");

    let g = |n: &str, split: Split| {
        r.groups
            .iter()
            .find(|g| g.split == split && g.coords == [("data.n".to_string(), n.to_string())])
            .unwrap()
    };
    // 0.20, 0.30, 0.25: mean 0.25, sd 0.05, t(2) = 4.3027, half-width 4.3027 * 0.05 / sqrt(3) = 0.124208.
    let t16 = g("16", Split::Test);
    assert!((t16.one_shot.mean - 0.25).abs() < 1e-12);
    assert!((t16.one_shot.half_width.unwrap() - 0.124208).abs() < 1e-6, "{:?}", t16.one_shot);
    assert_eq!(t16.one_shot.n, 3);
    assert!((t16.train_one_shot.unwrap().mean - 0.02).abs() < 1e-12);
    assert!((t16.closeness_copy.unwrap().mean - 0.125).abs() < 1e-12);
    assert!((t16.success_05.unwrap().mean - 0.75).abs() < 1e-12, "{:?}", t16.success_05);
    assert!((t16.success_10.unwrap().mean - 1.0).abs() < 1e-12);
    assert!((t16.copy_one_shot.unwrap() - 0.006).abs() < 1e-12);
    assert!((t16.train_s.mean - 20.0).abs() < 1e-12);
    // 0.05, 0.07: mean 0.06, sd 0.014142, t(1) = 12.7062, half-width 12.7062 * 0.01 = 0.127062.
    let t64 = g("64", Split::Test);
    assert!((t64.one_shot.mean - 0.06).abs() < 1e-12);
    assert!((t64.one_shot.half_width.unwrap() - 0.127062).abs() < 1e-6, "{:?}", t64.one_shot);
    assert_eq!(t64.points, ["data.n=64,seed=0", "data.n=64,seed=1"]);
    // The attempts curves across seeds: attempt 3 is the one-shot figure here.
    let a16 = r
        .attempts
        .iter()
        .find(|g| g.split == Split::Test && g.coords == [("data.n".to_string(), "16".to_string())])
        .unwrap();
    assert_eq!(a16.model.len(), 3);
    assert!((a16.model[0].mean - 0.25).abs() < 1e-12 && (a16.model[2].mean - 0.25).abs() < 1e-12);
    assert!((a16.model[2].half_width.unwrap() - 0.124208).abs() < 1e-6);
    assert!((a16.model_success_05[1].mean - 0.75).abs() < 1e-12, "{:?}", a16.model_success_05);
    assert_eq!(a16.references, [("mean".to_string(), vec![0.24, 0.24, 0.24])]);
    assert!(files.iter().any(|f| f.ends_with("attempts.png")));

    let csv = std::fs::read_to_string(plan.results_dir().join("summary.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 12);
    assert!(lines[0].starts_with("index,id,status,data.n,seed,split,pairing,tasks,zero_shot,zero_shot_ci,one_shot,one_shot_ci,train_one_shot"), "{}", lines[0]);
    assert!(lines[1].starts_with("0,\"data.n=16,seed=0\",done,16,0,test,same,10,0.250000,0.010000,0.200000,0.010000,0.010000,0.006000,0.240000"), "{}", lines[1]);
    assert!(
        lines.iter().any(|l| l.starts_with("5,\"data.n=64,seed=2\",failed,64,2,,,")
            && l.ends_with("out of memory")),
        "{csv}"
    );
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(plan.results_dir().join("summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(json["groups"].as_array().unwrap().len(), 4);
    assert!(
        files.iter().any(|f| f.ends_with("one_shot.png"))
            && files.iter().any(|f| f.ends_with("curves.png"))
    );

    // With a point's summary gone, it is listed as missing.
    std::fs::remove_file(plan.summary_path(&plan.points[4])).unwrap();
    let (r, _) = icrl_sweep::report::build(&plan).unwrap();
    assert_eq!(r.missing, ["data.n=64,seed=1"]);
    assert!(r.rows.iter().any(|row| row.id == "data.n=64,seed=1" && row.status == "missing"));
}

#[test]
fn two_crossed_axes_get_a_heatmap() {
    let root = tempfile::tempdir().unwrap();
    let file = root.path().join("cap.toml");
    std::fs::write(
        &file,
        "name = \"cap\"\n[grid]\n\"model.n_layer\" = [1, 2]\n\"model.n_embd\" = [32, 64]\n",
    )
    .unwrap();
    let plan = Plan::load(&file, root.path()).unwrap();
    for (i, p) in plan.points.iter().enumerate() {
        let mut s = icrl_sweep::point::failed_summary(&plan, p, 2, "");
        s.status = Status::Done;
        s.error = None;
        s.evals = vec![eval(Split::Test, 0.1 * (i + 1) as f64), eval(Split::Train, 0.01)];
        summary::write(&plan, p, &s).unwrap();
    }
    let (_, files) = icrl_sweep::results::write(&plan).unwrap();
    let heat = files.iter().find(|f| f.ends_with("heatmap.png")).expect("a heatmap");
    let img = image::open(heat).unwrap().to_rgb8();
    // The lowest value is drawn in viridis's dark purple, the highest in its yellow.
    let has = |c: [u8; 3]| img.pixels().any(|p| p.0.iter().zip(c).all(|(a, b)| a.abs_diff(b) < 12));
    assert!(has([68, 1, 84]) && has([254, 232, 37]), "viridis ends missing from the heatmap");
}

#[test]
fn an_ablation_gets_bars_per_point_with_the_base_as_a_line() {
    let root = tempfile::tempdir().unwrap();
    let file = root.path().join("abl.toml");
    let text = "name = \"abl\"\npoints_mode = \"cross\"\n[grid]\n\"data.n\" = [16, 64]\nseed = [0, 1]\n[[point]]\nid = \"base\"\n[[point]]\nid = \"no-shear\"\nset = { \"data.env.augment.shear\" = 0.0 }\n[[point]]\nid = \"no-zoom\"\nset = { \"data.env.augment.zoom\" = 0.0 }\n";
    std::fs::write(&file, text).unwrap();
    let plan = Plan::load(&file, root.path()).unwrap();
    assert_eq!(plan.points.len(), 12);
    for (i, p) in plan.points.iter().enumerate() {
        let mut s = icrl_sweep::point::failed_summary(&plan, p, 2, "");
        s.status = Status::Done;
        s.error = None;
        s.evals = vec![eval(Split::Test, 0.05 + 0.01 * i as f64), eval(Split::Train, 0.01)];
        summary::write(&plan, p, &s).unwrap();
    }
    let (r, files) = icrl_sweep::results::write(&plan).unwrap();
    assert_eq!(
        r.groups.iter().filter(|g| g.split == Split::Test).count(),
        6,
        "3 points x 2 N, seeds averaged"
    );
    let bars = files.iter().find(|f| f.ends_with("bars.png")).expect("a bar chart");
    let img = image::open(bars).unwrap().to_rgb8();
    let has = |c: (u8, u8, u8)| img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
    assert!(
        has(icrl_env::shared::plot::category_colour(0))
            && has(icrl_env::shared::plot::category_colour(1)),
        "a bar colour per N"
    );
    // A grid alone gets no bar chart.
    let file = root.path().join("grid.toml");
    std::fs::write(&file, "name = \"grid\"\n[grid]\n\"data.n\" = [16]\n").unwrap();
    let plan = Plan::load(&file, root.path()).unwrap();
    let mut s = icrl_sweep::point::failed_summary(&plan, &plan.points[0], 2, "");
    s.status = Status::Done;
    s.evals = vec![eval(Split::Test, 0.1)];
    summary::write(&plan, &plan.points[0], &s).unwrap();
    let (_, files) = icrl_sweep::results::write(&plan).unwrap();
    assert!(!files.iter().any(|f| f.ends_with("bars.png")));
}

#[test]
fn summaries_written_before_success_rates_were_recorded_still_read() {
    let mut v = serde_json::to_value(eval(Split::Test, 0.2)).unwrap();
    let fields = v.as_object_mut().unwrap();
    assert!(
        fields.remove("one_shot_success").is_some() && fields.remove("one_shot_return").is_some()
    );
    let old: Evaluation = serde_json::from_value(v).unwrap();
    assert!(old.one_shot_success.is_empty() && old.one_shot_return.is_none());
    assert_eq!(old.success_below(0.05), None);
    assert_eq!(eval(Split::Test, 0.2).success_below(0.05), Some(0.8));
}
