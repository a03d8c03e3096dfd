//! Aggregating a sweep's finished points: `summary.csv` and `summary.json`
//! (one row per point and evaluation; points that are missing or failed are
//! rows too, never dropped) and, across seeds, means with 95% Student-t
//! intervals ([`crate::results`] writes them, with the figures).

use icrl_env::{Pairing, Split};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::plan::{Plan, SEED_AXIS};
use crate::stats::SeedStat;
use crate::summary::{self, Evaluation, PointSummary, Status};

/// One row of `summary.csv`: a point on one split and pairing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// The point's number.
    pub index: usize,
    /// The point's id.
    pub id: String,
    /// `done`, `failed` or `missing`.
    pub status: String,
    /// The point's coordinates, seed included.
    pub coords: Vec<(String, String)>,
    /// The split (none for a point without figures).
    pub split: Option<Split>,
    /// The pairing.
    pub pairing: Option<Pairing>,
    /// Tasks evaluated.
    pub tasks: Option<usize>,
    /// The model's zero-shot distance and its 95% task interval.
    pub zero_shot: Option<f64>,
    /// Half-width of `zero_shot`'s interval.
    pub zero_shot_ci: Option<f64>,
    /// The model's one-shot distance.
    pub one_shot: Option<f64>,
    /// Half-width of `one_shot`'s interval.
    pub one_shot_ci: Option<f64>,
    /// The model's one-shot distance on its training tasks (same pairing).
    pub train_one_shot: Option<f64>,
    /// Copy's one-shot distance on the same tasks.
    pub copy_one_shot: Option<f64>,
    /// The mean policy's one-shot distance on the same tasks.
    pub mean_one_shot: Option<f64>,
    /// F-PS's one-shot distance (finite pools).
    pub fps_one_shot: Option<f64>,
    /// Mean distance of the model's one-shot actions to F-PS's.
    pub closeness_fps: Option<f64>,
    /// Mean distance of the model's one-shot actions to copy's.
    pub closeness_copy: Option<f64>,
    /// Share of one-shot trials with mean distance below 0.05.
    pub success_05: Option<f64>,
    /// Share of one-shot trials with mean distance below 0.1.
    pub success_10: Option<f64>,
    /// The model's mean one-shot return.
    pub one_shot_return: Option<f64>,
    /// Optimiser steps.
    pub steps: Option<usize>,
    /// Training seconds (of the process that finished it).
    pub train_s: Option<f64>,
    /// Evaluation seconds.
    pub eval_s: Option<f64>,
    /// The revision that produced it.
    pub git_rev: Option<String>,
    /// Why it failed.
    pub error: Option<String>,
}

/// A point across its seeds on one split and pairing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    /// The coordinates without the seed.
    pub coords: Vec<(String, String)>,
    /// The split.
    pub split: Split,
    /// The pairing.
    pub pairing: Pairing,
    /// The finished points in the group.
    pub points: Vec<String>,
    /// One-shot distance across seeds.
    pub one_shot: SeedStat,
    /// Zero-shot distance across seeds.
    pub zero_shot: SeedStat,
    /// Training-task one-shot distance across seeds.
    pub train_one_shot: Option<SeedStat>,
    /// Closeness to F-PS across seeds.
    pub closeness_fps: Option<SeedStat>,
    /// Closeness to copy across seeds.
    pub closeness_copy: Option<SeedStat>,
    /// One-shot success below 0.05 across seeds.
    pub success_05: Option<SeedStat>,
    /// One-shot success below 0.1 across seeds.
    pub success_10: Option<SeedStat>,
    /// Copy's one-shot distance (the mean over the group's points).
    pub copy_one_shot: Option<f64>,
    /// The mean policy's one-shot distance (the mean over the group's points).
    pub mean_one_shot: Option<f64>,
    /// Training seconds across seeds.
    pub train_s: SeedStat,
}

/// The whole aggregation (`summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The sweep's name.
    pub sweep: String,
    /// The sweep file.
    pub file: String,
    /// Points planned.
    pub points: usize,
    /// Points finished.
    pub done: usize,
    /// Points that failed, with their error.
    pub failed: Vec<(String, String)>,
    /// Points with no summary yet.
    pub missing: Vec<String>,
    /// One row per point and evaluation.
    pub rows: Vec<Row>,
    /// Across seeds.
    pub groups: Vec<Group>,
    /// With `eval.attempts`: the distance per attempt across seeds, per
    /// point (seed left out) and split.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub attempts: Vec<AttemptGroup>,
    /// The same with `eval.attempt_noise`: every policy exploring.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub attempts_explored: Vec<AttemptGroup>,
}

/// The learning curve from reward alone of a point across its seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttemptGroup {
    /// The coordinates without the seed.
    pub coords: Vec<(String, String)>,
    /// The split.
    pub split: Split,
    /// The finished points in the group.
    pub points: Vec<String>,
    /// The model's distance at attempt 1, 2, ... across seeds (each seed's
    /// mean over tasks).
    pub model: Vec<SeedStat>,
    /// The model's share of attempts under 0.05, across seeds.
    pub model_success_05: Vec<SeedStat>,
    /// Each reference policy's distance per attempt (the mean over the
    /// group's points).
    pub references: Vec<(String, Vec<f64>)>,
}

/// Groups the points' attempts curves (`curves` of each evaluation) by
/// coordinates (seed left out) and split.
fn attempt_groups(
    finished: &Finished,
    curves_of: fn(&crate::summary::Evaluation) -> &Vec<icrl_env::AttemptCurve>,
) -> Vec<AttemptGroup> {
    let mut keys: Vec<(Vec<(String, String)>, Split)> = Vec::new();
    for (_, s) in finished {
        for e in s.evals.iter().filter(|e| !curves_of(e).is_empty()) {
            let k = (without_seed(&s.coords), e.split);
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
    }
    keys.into_iter()
        .filter_map(|(coords, split)| {
            let members: Vec<(&str, &Vec<icrl_env::AttemptCurve>)> = finished
                .iter()
                .filter(|(_, s)| without_seed(&s.coords) == coords)
                .filter_map(|(_, s)| {
                    let e =
                        s.evals.iter().find(|e| e.split == split && !curves_of(e).is_empty())?;
                    Some((s.id.as_str(), curves_of(e)))
                })
                .collect();
            let k = members.iter().map(|(_, c)| c[0].distance.len()).min()?;
            let per_attempt = |f: &dyn Fn(&icrl_env::AttemptCurve, usize) -> f64| {
                (0..k)
                    .map(|j| {
                        let v: Vec<f64> = members.iter().map(|(_, c)| f(&c[0], j)).collect();
                        SeedStat::of(&v)
                    })
                    .collect::<Option<Vec<SeedStat>>>()
            };
            let model = per_attempt(&|c, j| c.distance[j].mean)?;
            let model_success_05 =
                per_attempt(&|c, j| c.success[j].first().map_or(f64::NAN, |s| s.rate))?;
            let names: Vec<String> =
                members[0].1.iter().skip(1).map(|c| c.policy.clone()).collect();
            let references = names
                .into_iter()
                .map(|name| {
                    let curves: Vec<&icrl_env::AttemptCurve> = members
                        .iter()
                        .filter_map(|(_, cs)| cs.iter().skip(1).find(|c| c.policy == name))
                        .collect();
                    let mean = (0..k)
                        .map(|j| {
                            curves.iter().map(|c| c.distance[j].mean).sum::<f64>()
                                / curves.len().max(1) as f64
                        })
                        .collect();
                    (name, mean)
                })
                .collect();
            Some(AttemptGroup {
                coords,
                split,
                points: members.iter().map(|(id, _)| id.to_string()).collect(),
                model,
                model_success_05,
                references,
            })
        })
        .collect()
}

/// The finished points' summaries, in plan order.
pub type Finished = Vec<(usize, PointSummary)>;

fn empty_row(
    index: usize,
    id: &str,
    status: &str,
    coords: &[(String, String)],
    error: Option<String>,
) -> Row {
    Row {
        index,
        id: id.to_string(),
        status: status.to_string(),
        coords: coords.to_vec(),
        split: None,
        pairing: None,
        tasks: None,
        zero_shot: None,
        zero_shot_ci: None,
        one_shot: None,
        one_shot_ci: None,
        train_one_shot: None,
        copy_one_shot: None,
        mean_one_shot: None,
        fps_one_shot: None,
        success_05: None,
        success_10: None,
        one_shot_return: None,
        closeness_fps: None,
        closeness_copy: None,
        steps: None,
        train_s: None,
        eval_s: None,
        git_rev: None,
        error,
    }
}

fn eval_row(index: usize, s: &PointSummary, e: &Evaluation) -> Row {
    let train = s.eval(Split::Train, e.pairing).map(|t| t.one_shot.mean);
    Row {
        split: Some(e.split),
        pairing: Some(e.pairing),
        tasks: Some(e.tasks),
        zero_shot: Some(e.zero_shot.mean),
        zero_shot_ci: Some(e.zero_shot.half_width),
        one_shot: Some(e.one_shot.mean),
        one_shot_ci: Some(e.one_shot.half_width),
        train_one_shot: train,
        copy_one_shot: e.reference_one_shot("copy"),
        mean_one_shot: e.reference_one_shot("mean"),
        fps_one_shot: e.reference_one_shot("F-PS"),
        closeness_fps: e.closeness_fps.map(|i| i.mean),
        closeness_copy: e.closeness_copy.map(|i| i.mean),
        success_05: e.success_below(0.05),
        success_10: e.success_below(0.1),
        one_shot_return: e.one_shot_return.map(|i| i.mean),
        steps: Some(s.steps),
        train_s: Some(s.train_s),
        eval_s: Some(s.eval_s),
        git_rev: Some(s.git_rev.clone()),
        ..empty_row(index, &s.id, "done", &s.coords, None)
    }
}

/// Reads every point's summary and aggregates them.
pub fn build(plan: &Plan) -> Result<(Report, Finished)> {
    let mut rows = Vec::new();
    let (mut failed, mut missing, mut finished) = (Vec::new(), Vec::new(), Vec::new());
    for p in &plan.points {
        match summary::read(plan, p)? {
            None => {
                missing.push(p.id.clone());
                rows.push(empty_row(p.index, &p.id, "missing", &p.coords, None));
            }
            Some(s) if s.status == Status::Failed => {
                let error = s.error.clone().unwrap_or_default();
                failed.push((p.id.clone(), error.clone()));
                rows.push(empty_row(p.index, &p.id, "failed", &p.coords, Some(error)));
            }
            Some(s) => {
                rows.extend(s.evals.iter().map(|e| eval_row(p.index, &s, e)));
                finished.push((p.index, s));
            }
        }
    }
    let groups = groups(&rows);
    let report = Report {
        sweep: plan.sweep.name.clone(),
        file: plan.file.display().to_string(),
        points: plan.points.len(),
        done: finished.len(),
        failed,
        missing,
        rows,
        groups,
        attempts: attempt_groups(&finished, |e| &e.attempts),
        attempts_explored: attempt_groups(&finished, |e| &e.attempts_explored),
    };
    Ok((report, finished))
}

/// The coordinates without the seed axis.
pub fn without_seed(coords: &[(String, String)]) -> Vec<(String, String)> {
    coords.iter().filter(|(k, _)| k != SEED_AXIS).cloned().collect()
}

fn stat(rows: &[&Row], f: impl Fn(&Row) -> Option<f64>) -> Option<SeedStat> {
    let v: Vec<f64> = rows.iter().filter_map(|r| f(r)).collect();
    if v.len() < rows.len() {
        return None; // a figure some seeds lack is not averaged over the others
    }
    SeedStat::of(&v)
}

/// Groups the finished rows by coordinates (seed left out), split and pairing, in plan order.
pub fn groups(rows: &[Row]) -> Vec<Group> {
    let mut keys: Vec<(Vec<(String, String)>, Split, Pairing)> = Vec::new();
    for r in rows {
        if let (Some(split), Some(pairing)) = (r.split, r.pairing) {
            let k = (without_seed(&r.coords), split, pairing);
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
    }
    keys.into_iter()
        .map(|(coords, split, pairing)| {
            let members: Vec<&Row> = rows
                .iter()
                .filter(|r| {
                    r.split == Some(split)
                        && r.pairing == Some(pairing)
                        && without_seed(&r.coords) == coords
                })
                .collect();
            let mean_of = |f: fn(&Row) -> Option<f64>| stat(&members, f).map(|s| s.mean);
            Group {
                points: members.iter().map(|r| r.id.clone()).collect(),
                one_shot: stat(&members, |r| r.one_shot)
                    .expect("finished rows have one-shot figures"),
                zero_shot: stat(&members, |r| r.zero_shot)
                    .expect("finished rows have zero-shot figures"),
                train_one_shot: stat(&members, |r| r.train_one_shot),
                closeness_fps: stat(&members, |r| r.closeness_fps),
                closeness_copy: stat(&members, |r| r.closeness_copy),
                success_05: stat(&members, |r| r.success_05),
                success_10: stat(&members, |r| r.success_10),
                copy_one_shot: mean_of(|r| r.copy_one_shot),
                mean_one_shot: mean_of(|r| r.mean_one_shot),
                train_s: stat(&members, |r| r.train_s).expect("finished rows have a training time"),
                coords,
                split,
                pairing,
            }
        })
        .collect()
}

fn fmt(v: Option<f64>) -> String {
    v.map_or(String::new(), |x| format!("{x:.6}"))
}

/// `summary.csv`: one row per point and evaluation, a column per axis.
pub fn to_csv(plan: &Plan, report: &Report) -> Result<Vec<u8>> {
    let mut axes: Vec<String> = Vec::new();
    for r in &report.rows {
        for (k, _) in &r.coords {
            if !axes.contains(k) {
                axes.push(k.clone());
            }
        }
    }
    let csv_err = |e: csv::Error| Error::io(&plan.results_dir().join("summary.csv"), e);
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = ["index", "id", "status"].iter().map(|s| s.to_string()).collect();
    header.extend(axes.iter().cloned());
    header.extend(
        [
            "split",
            "pairing",
            "tasks",
            "zero_shot",
            "zero_shot_ci",
            "one_shot",
            "one_shot_ci",
            "train_one_shot",
            "copy_one_shot",
            "mean_one_shot",
            "fps_one_shot",
            "closeness_fps",
            "closeness_copy",
            "success_05",
            "success_10",
            "one_shot_return",
            "steps",
            "train_s",
            "eval_s",
            "git_rev",
            "error",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    w.write_record(&header).map_err(csv_err)?;
    for r in &report.rows {
        let mut rec = vec![r.index.to_string(), r.id.clone(), r.status.clone()];
        rec.extend(axes.iter().map(|a| {
            r.coords.iter().find(|(k, _)| k == a).map_or(String::new(), |(_, v)| v.clone())
        }));
        rec.push(r.split.map_or(String::new(), |s| s.to_string()));
        rec.push(r.pairing.map_or(String::new(), |p| p.to_string()));
        rec.push(r.tasks.map_or(String::new(), |t| t.to_string()));
        for v in [
            r.zero_shot,
            r.zero_shot_ci,
            r.one_shot,
            r.one_shot_ci,
            r.train_one_shot,
            r.copy_one_shot,
            r.mean_one_shot,
            r.fps_one_shot,
            r.closeness_fps,
            r.closeness_copy,
            r.success_05,
            r.success_10,
            r.one_shot_return,
        ] {
            rec.push(fmt(v));
        }
        rec.push(r.steps.map_or(String::new(), |s| s.to_string()));
        rec.push(r.train_s.map_or(String::new(), |s| format!("{s:.1}")));
        rec.push(r.eval_s.map_or(String::new(), |s| format!("{s:.1}")));
        rec.push(r.git_rev.clone().unwrap_or_default());
        rec.push(r.error.clone().unwrap_or_default());
        w.write_record(&rec).map_err(csv_err)?;
    }
    w.into_inner().map_err(|e| Error::io(&plan.results_dir().join("summary.csv"), e))
}

/// Coordinates as `key=value, ...` (`all points` when there are none).
pub fn label_of(c: &[(String, String)]) -> String {
    if c.is_empty() {
        "all points".into()
    } else {
        c.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(", ")
    }
}
