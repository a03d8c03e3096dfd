//! The sweep's figures, as PNGs beside its tables:
//! - `one_shot.png`: one-shot distance against the first axis (held-out
//!   tasks left, training tasks right), the mean across seeds with its 95%
//!   band, one line per combination of the other axes, copy and the mean
//!   policy drawn as references;
//! - `heatmap.png`: when two or more axes are crossed, the held-out one-shot
//!   distance over the last two (viridis, the value written in each cell), one
//!   panel per combination of the others;
//! - `curves.png`: every point's training curve (held-out and training-task
//!   one-shot against step), coloured by the first axis;
//! - `losses.png`: the teacher-forced loss of each episode position against
//!   step (held-out sequences left, training-task ones right; episode 1
//!   solid, later episodes dashed), coloured by the first axis: the paper's
//!   loss curves (points that recorded them);
//! - `bars.png`: for sweeps of listed points (an ablation), the held-out
//!   one-shot distance per point as bars with their 95% interval across
//!   seeds (over tasks when a point has one seed) and each seed's figure as
//!   a dot, one colour per combination of the grid's other axes, and the point
//!   named [`BASE_POINT`] (nothing removed) drawn as a dashed line instead;
//!   the axis ends above the tallest seed, so a wide across-seed interval
//!   (two seeds) is cut at the top, its end left open.
//!
//! Categories use the Okabe-Ito palette ([`icrl_env::shared::plot::OKABE_ITO`]).

use std::path::{Path, PathBuf};

use icrl_env::shared::plot::{category_colour, DrawResult};
use icrl_env::{Pairing, Split};
use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

use crate::error::{Error, Result};
use crate::plan::{Plan, POINT_AXIS, SEED_AXIS};
use crate::report::{Finished, Group, Report};

type Coords = Vec<(String, String)>;

/// The `[[point]]` id that `bars.png` draws as the reference line.
pub const BASE_POINT: &str = "base";

fn rgb(c: (u8, u8, u8)) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// The values an axis takes, in plan order.
fn axis_values(plan: &Plan, axis: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for p in &plan.points {
        if let Some((_, v)) = p.coords.iter().find(|(k, _)| k == axis) {
            if !out.contains(v) {
                out.push(v.clone());
            }
        }
    }
    out
}

fn value_of<'a>(coords: &'a Coords, axis: &str) -> Option<&'a str> {
    coords.iter().find(|(k, _)| k == axis).map(|(_, v)| v.as_str())
}

/// The combinations of `axes` that occur, in plan order.
fn combinations(plan: &Plan, axes: &[String]) -> Vec<Coords> {
    let mut out: Vec<Coords> = Vec::new();
    for p in &plan.points {
        let c: Coords = axes
            .iter()
            .filter_map(|a| value_of(&p.coords, a).map(|v| (a.clone(), v.to_string())))
            .collect();
        if !out.contains(&c) {
            out.push(c);
        }
    }
    out
}

use crate::report::label_of as label;

fn matches(g: &Group, c: &Coords) -> bool {
    c.iter().all(|(k, v)| value_of(&g.coords, k) == Some(v.as_str()))
}

/// Draws every figure the sweep's shape allows; returns the files written.
pub fn draw_all(
    plan: &Plan,
    report: &Report,
    finished: &Finished,
    dir: &Path,
) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    if report.groups.is_empty() {
        return Ok(out);
    }
    let pairing = plan.sweep.eval.pairings[0];
    let path = dir.join("one_shot.png");
    one_shot_lines(plan, report, pairing, &path)?;
    out.push(path);
    if plan.plot_axes().len() >= 2 {
        let path = dir.join("heatmap.png");
        heatmap(plan, report, pairing, &path)?;
        out.push(path);
    }
    if plan.plot_axes().first().map(String::as_str) == Some(POINT_AXIS) {
        let path = dir.join("bars.png");
        bars(plan, report, finished, pairing, &path)?;
        out.push(path);
    }
    let path = dir.join("curves.png");
    curves(plan, finished, &path)?;
    out.push(path);
    for (groups, file, how) in [
        (&report.attempts, "attempts.png", ""),
        (&report.attempts_explored, "attempts_explored.png", ", exploring"),
    ] {
        if groups.iter().any(|g| g.split == Split::Test) {
            let path = dir.join(file);
            attempts(plan, groups, how, &path)?;
            out.push(path);
        }
    }
    if finished.iter().any(|(_, s)| s.curve.iter().any(|r| !r.test_loss_by_episode.is_empty())) {
        let path = dir.join("losses.png");
        losses(plan, finished, &path)?;
        out.push(path);
    }
    Ok(out)
}

/// `attempts.png`: the held-out distance per attempt with no demonstration,
/// one line per point (the mean across seeds with its 95% t interval; over
/// tasks when a point has one seed, drawn without a bar), and the first
/// point's references as thin muted lines.
fn attempts(
    plan: &Plan,
    all: &[crate::report::AttemptGroup],
    how: &str,
    path: &Path,
) -> Result<()> {
    use icrl_runtime::report::attempts_plot::{plot_attempt_curves, CurveLine};
    let groups: Vec<&crate::report::AttemptGroup> =
        all.iter().filter(|g| g.split == Split::Test).collect();
    let mut lines: Vec<CurveLine> = groups
        .iter()
        .map(|g| CurveLine {
            label: format!("{} ({} seeds)", label(&g.coords), g.points.len()),
            points: g
                .model
                .iter()
                .map(|s| icrl_env::Interval {
                    mean: s.mean,
                    half_width: s.half_width.unwrap_or(0.0),
                    n: s.n,
                })
                .collect(),
            reference: false,
        })
        .collect();
    if let Some(first) = groups.first() {
        for (name, means) in &first.references {
            lines.push(CurveLine {
                label: name.clone(),
                points: means
                    .iter()
                    .map(|&m| icrl_env::Interval { mean: m, half_width: 0.0, n: 1 })
                    .collect(),
                reference: true,
            });
        }
    }
    let title =
        format!("{}: held-out distance per own attempt (no demonstration{how})", plan.sweep.name);
    plot_attempt_curves(&lines, &title, path).map_err(|e| Error::io(path, e.to_string()))
}

/// Colours of the per-point curves: by the point's value on the first
/// plotted axis, each colour named in the legend once per panel.
struct PointColours {
    axis: Option<String>,
    values: Vec<String>,
    named: Vec<bool>,
}

impl PointColours {
    fn new(plan: &Plan) -> Self {
        let axis = plan.plot_axes().first().cloned();
        let values = axis.as_ref().map_or_else(Vec::new, |a| axis_values(plan, a));
        let named = vec![false; values.len().max(1)];
        PointColours { axis, values, named }
    }

    /// Starts a panel: every colour is named again.
    fn new_panel(&mut self) {
        self.named.iter_mut().for_each(|n| *n = false);
    }

    /// The colour of a point's curves, and its legend name the first time
    /// the panel draws that colour.
    fn of(&mut self, coords: &Coords) -> (RGBColor, Option<String>) {
        let ci = self
            .axis
            .as_ref()
            .and_then(|a| value_of(coords, a))
            .and_then(|v| self.values.iter().position(|x| x == v))
            .unwrap_or(0);
        let name = (!std::mem::replace(&mut self.named[ci], true)).then(|| {
            self.axis
                .as_ref()
                .map_or_else(|| "points".to_string(), |a| format!("{a}={}", self.values[ci]))
        });
        (rgb(category_colour(ci)), name)
    }
}

/// The last step any finished point recorded (at least 1).
fn max_step(finished: &Finished) -> f64 {
    finished.iter().flat_map(|(_, s)| s.curve.iter().map(|r| r.step)).max().unwrap_or(1).max(1)
        as f64
}

/// A legend entry: a short line in `colour`.
fn legend_line(colour: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
}

/// A 1200 x 480 figure of two panels, held-out (0) then training tasks (1):
/// `draw(panel, builder, text)` builds and fills each panel's chart from a
/// builder that has the margins and the caption `caption(what)`.
fn two_panels(
    path: &Path,
    caption: impl Fn(&str) -> String,
    mut draw: impl FnMut(usize, &mut ChartBuilder<BitMapBackend>, bool) -> DrawResult,
) -> Result<()> {
    let (w, h) = (1200u32, 480u32);
    icrl_env::shared::plot::draw_png(w, h, path, |root, text| {
        for (pi, panel) in root.split_evenly((1, 2)).iter().enumerate() {
            let mut b = ChartBuilder::on(panel);
            b.margin(12).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text {
                70
            } else {
                5
            });
            if text {
                b.caption(
                    caption(if pi == 0 { "held-out" } else { "training-task" }),
                    ("sans-serif", 17),
                );
            }
            draw(pi, &mut b, text)?;
        }
        Ok(())
    })?;
    Ok(())
}

/// A record's teacher-forced loss per episode, on held-out or training sequences.
fn episode_losses(r: &icrl_trainer::train::EvalRecord, held_out: bool) -> &[f64] {
    if held_out {
        &r.test_loss_by_episode
    } else {
        &r.train_loss_by_episode
    }
}

/// Teacher-forced loss per episode position against step, log scale.
fn losses(plan: &Plan, finished: &Finished, path: &Path) -> Result<()> {
    let mut colours = PointColours::new(plan);
    let max_step = max_step(finished);
    let all = || {
        finished.iter().flat_map(|(_, s)| {
            s.curve.iter().flat_map(|r| {
                r.test_loss_by_episode.iter().chain(&r.train_loss_by_episode).copied()
            })
        })
    };
    let (lo, hi) = all()
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0f64), |(a, b), v| (a.min(v), b.max(v)));
    let (lo, hi) = if hi > lo { (lo * 0.8, hi * 1.25) } else { (1e-4, 1.0) };
    two_panels(
        path,
        |what| format!("{what} sequences: teacher-forced loss per episode"),
        |pi, b, text| {
            let mut chart = b.build_cartesian_2d(0f64..max_step, (lo..hi).log_scale())?;
            let mut mesh = chart.configure_mesh();
            if text {
                mesh.x_desc("step").y_desc("loss (episode 1 solid, later dashed)");
            }
            mesh.draw()?;
            colours.new_panel();
            for (_, s) in finished {
                let (colour, name) = colours.of(&s.coords);
                let k = s.curve.iter().map(|r| episode_losses(r, pi == 0).len()).max().unwrap_or(0);
                for e in 0..k {
                    let pts: Vec<(f64, f64)> = s
                        .curve
                        .iter()
                        .filter_map(|r| {
                            episode_losses(r, pi == 0)
                                .get(e)
                                .filter(|v| v.is_finite() && **v > 0.0)
                                .map(|v| (r.step as f64, *v))
                        })
                        .collect();
                    if e == 0 {
                        let series =
                            chart.draw_series(LineSeries::new(pts, colour.stroke_width(2)))?;
                        if let (true, Some(name)) = (text, &name) {
                            series.label(name).legend(legend_line(colour));
                        }
                    } else {
                        chart.draw_series(DashedLineSeries::new(
                            pts,
                            8,
                            5,
                            colour.stroke_width(2),
                        ))?;
                    }
                }
            }
            if text {
                icrl_env::shared::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
            }
            Ok(())
        },
    )
}

/// The top of `bars.png`'s axis for groups of (mean, each seed's mean and
/// interval over tasks): 15% above the tallest seed's interval or mean.
fn bars_axis_top(groups: impl Iterator<Item = (f64, Vec<(f64, f64)>)>) -> f64 {
    groups
        .flat_map(|(mean, seeds)| seeds.into_iter().map(|(m, hw)| m + hw).chain([mean]))
        .fold(0.01f64, f64::max)
        * 1.15
}

/// The drawing-order oracles `bars.png` marks on each bar when a sweep scores
/// them (`eval.oracles`): the open-loop floor and the search by reward.
const ORACLE_MARKS: [(&str, RGBColor); 2] =
    [("order-blind", RGBColor(200, 30, 30)), ("order-search", RGBColor(20, 150, 60))];

/// Held-out one-shot per listed point, as grouped bars with their interval
/// across seeds (with one seed, the point's interval over tasks); the base
/// point as a dashed line per series; with `eval.oracles`, the [`ORACLE_MARKS`] on each bar.
fn bars(
    plan: &Plan,
    report: &Report,
    finished: &Finished,
    pairing: Pairing,
    path: &Path,
) -> Result<()> {
    let variants: Vec<String> =
        axis_values(plan, POINT_AXIS).into_iter().filter(|v| v != BASE_POINT).collect();
    let series = combinations(plan, &plan.plot_axes()[1..]);
    let series: Vec<Coords> = series.into_iter().take(8).collect();
    let groups: Vec<&Group> =
        report.groups.iter().filter(|g| g.split == Split::Test && g.pairing == pairing).collect();
    let find = |variant: &str, sc: &Coords| {
        groups
            .iter()
            .copied()
            .find(|g| value_of(&g.coords, POINT_AXIS) == Some(variant) && matches(g, sc))
    };
    // Each seed's own held-out one-shot figure (and its interval over tasks), drawn as dots on the bar.
    let seeds_of = |g: &Group| -> Vec<(f64, f64)> {
        g.points
            .iter()
            .filter_map(|id| finished.iter().find(|(_, s)| &s.id == id))
            .filter_map(|(_, s)| {
                s.eval(Split::Test, pairing).map(|e| (e.one_shot.mean, e.one_shot.half_width))
            })
            .collect()
    };
    // The axis ends above the tallest seed (with its interval over tasks), not at the top of an
    // across-seed interval: with two seeds that interval is 12.7 standard errors wide and would
    // squash every bar; a whisker that runs past the axis is cut there, its end left open.
    let ymax = bars_axis_top(groups.iter().map(|g| (g.one_shot.mean, seeds_of(g))));
    // With `eval.oracles`: the open-loop floor and the search, averaged over the group's seeds.
    let oracle_of = |g: &Group, name: &str| -> Option<f64> {
        let v: Vec<f64> = g
            .points
            .iter()
            .filter_map(|id| finished.iter().find(|(_, s)| &s.id == id))
            .filter_map(|(_, s)| {
                s.eval(Split::Test, pairing)?
                    .references
                    .iter()
                    .find(|r| r.policy == name)?
                    .one_shot
                    .map(|i| i.mean)
            })
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mut oracle_labelled = [false; ORACLE_MARKS.len()];
    let (w, h) = ((160 * variants.len().max(1) as u32 + 160).max(900), 520u32);
    icrl_env::shared::plot::draw_png(w, h, path, |root, text| {
        let mut b = ChartBuilder::on(root);
        b.margin(14).x_label_area_size(if text { 50 } else { 5 }).y_label_area_size(if text {
            60
        } else {
            5
        });
        if text {
            b.caption(
                format!(
                    "{}: held-out one-shot distance per point ({} pairing; dots: the seeds)",
                    plan.sweep.name, pairing
                ),
                ("sans-serif", 18),
            );
        }
        let n = variants.len().max(1) as f64;
        let mut chart = b.build_cartesian_2d(-0.5f64..n - 0.5, 0f64..ymax)?;
        let mut mesh = chart.configure_mesh();
        mesh.disable_x_mesh().x_labels(0);
        if text {
            mesh.y_desc("closed-loop mean per-step distance");
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw()?;
        let width = 0.8 / series.len().max(1) as f64;
        for (si, sc) in series.iter().enumerate() {
            let colour = rgb(category_colour(si));
            let mut labelled = false;
            for (vi, v) in variants.iter().enumerate() {
                let Some(g) = find(v, sc) else { continue };
                let x0 = vi as f64 - 0.4 + si as f64 * width;
                let (x1, y) = (x0 + width * 0.9, g.one_shot.mean);
                let s = chart.draw_series(std::iter::once(Rectangle::new(
                    [(x0, 0.0), (x1, y)],
                    colour.filled(),
                )))?;
                if text && !labelled {
                    labelled = true;
                    s.label(label(sc)).legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 20, y + 5)], colour.filled())
                    });
                }
                let over_tasks = || {
                    let (_, only) =
                        finished.iter().find(|(_, s)| g.points.first() == Some(&s.id))?;
                    Some(only.eval(Split::Test, pairing)?.one_shot.half_width)
                };
                let xm = (x0 + x1) / 2.0;
                if let Some(hw) = g.one_shot.half_width.or_else(over_tasks) {
                    let whisker = |y: f64| {
                        PathElement::new(
                            vec![(xm - width * 0.2, y), (xm + width * 0.2, y)],
                            BLACK.stroke_width(1),
                        )
                    };
                    let (low, high) = ((y - hw).max(0.0), (y + hw).min(ymax));
                    let mut parts = vec![
                        PathElement::new(vec![(xm, low), (xm, high)], BLACK.stroke_width(1)),
                        whisker(low),
                    ];
                    if y + hw <= ymax {
                        parts.push(whisker(high));
                    }
                    chart.draw_series(parts)?;
                }
                for (oi, (name, colour)) in ORACLE_MARKS.iter().enumerate() {
                    let Some(y) = oracle_of(g, name).filter(|&y| y <= ymax) else { continue };
                    let mark = PathElement::new(vec![(x0, y), (x1, y)], colour.stroke_width(3));
                    let s = chart.draw_series(std::iter::once(mark))?;
                    if text && !oracle_labelled[oi] {
                        oracle_labelled[oi] = true;
                        let colour = *colour;
                        s.label(format!("{name} (same tasks)")).legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
                        });
                    }
                }
                let seeds = seeds_of(g);
                if seeds.len() > 1 {
                    let dots = seeds
                        .iter()
                        .map(|&(m, _)| Circle::new((xm + width * 0.25, m), 3, BLACK.filled()));
                    chart.draw_series(dots)?;
                }
            }
            if let Some(base) = find(BASE_POINT, sc) {
                let y = base.one_shot.mean;
                let line =
                    DashedLineSeries::new([(-0.5, y), (n - 0.5, y)], 10, 6, colour.stroke_width(2));
                let s = chart.draw_series(line)?;
                if text {
                    let seeds = base.one_shot.n;
                    s.label(format!(
                        "{BASE_POINT}, {}: {y:.4} ({seeds} seed{})",
                        label(sc),
                        if seeds == 1 { "" } else { "s" }
                    ))
                    .legend(legend_line(colour));
                }
            }
        }
        if text {
            for (vi, v) in variants.iter().enumerate() {
                let (px, py) = chart.backend_coord(&(vi as f64, 0.0));
                let style = ("sans-serif", 15).into_font().color(&BLACK).pos(
                    plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Center,
                        plotters::style::text_anchor::VPos::Top,
                    ),
                );
                root.draw(&Text::new(v.clone(), (px, py + 8), style))?;
            }
            icrl_env::shared::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        }
        Ok(())
    })?;
    Ok(())
}

fn one_shot_lines(plan: &Plan, report: &Report, pairing: Pairing, path: &Path) -> Result<()> {
    let axes = plan.plot_axes();
    let x_axis = axes.first().cloned();
    let xs: Vec<String> = x_axis.as_ref().map_or(vec!["all".into()], |a| axis_values(plan, a));
    let series = combinations(plan, &axes.iter().skip(1).cloned().collect::<Vec<_>>());
    let series: Vec<Coords> = series.into_iter().take(8).collect();
    let (w, h) = (1200u32, 520u32);
    icrl_env::shared::plot::draw_png(w, h, path, |root, text| {
        let ymax = report
            .groups
            .iter()
            .flat_map(|g| {
                [
                    g.one_shot.mean + g.one_shot.half_width.unwrap_or(0.0),
                    g.mean_one_shot.unwrap_or(0.0),
                ]
            })
            .fold(0.01f64, f64::max)
            * 1.1;
        let panels = root.split_evenly((1, 2));
        for (panel, split) in panels.iter().zip([Split::Test, Split::Train]) {
            let groups: Vec<&Group> =
                report.groups.iter().filter(|g| g.split == split && g.pairing == pairing).collect();
            let mut b = ChartBuilder::on(panel);
            b.margin(12).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text {
                60
            } else {
                5
            });
            if text {
                let what = if split == Split::Test { "held-out tasks" } else { "training tasks" };
                b.caption(
                    format!("{}: one-shot distance, {what} ({} pairing)", plan.sweep.name, pairing),
                    ("sans-serif", 17),
                );
            }
            let mut chart = b.build_cartesian_2d((0..xs.len() - 1).into_segmented(), 0f64..ymax)?;
            let names = xs.clone();
            let fmt = move |v: &SegmentValue<usize>| match v {
                SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
                    names.get(*i).cloned().unwrap_or_default()
                }
                SegmentValue::Last => String::new(),
            };
            let mut mesh = chart.configure_mesh();
            mesh.x_label_formatter(&fmt).x_labels(xs.len() + 1);
            if text {
                mesh.x_desc(x_axis.clone().unwrap_or_else(|| "(seeds only)".into()))
                    .y_desc("closed-loop mean per-step distance");
            } else {
                mesh.disable_x_axis().disable_y_axis();
            }
            mesh.draw()?;
            // References: copy (the ideal one-shot learner in `same`) and the mean policy.
            for (name, colour, f) in [
                (
                    "copy",
                    RGBColor(0, 0, 0),
                    (|g: &Group| g.copy_one_shot) as fn(&Group) -> Option<f64>,
                ),
                ("mean policy", RGBColor(90, 90, 90), |g: &Group| g.mean_one_shot),
            ] {
                let v: Vec<f64> = groups.iter().filter_map(|g| f(g)).collect();
                if v.is_empty() {
                    continue;
                }
                let y = v.iter().sum::<f64>() / v.len() as f64;
                let s = chart.draw_series(LineSeries::new(
                    [(SegmentValue::Exact(0), y), (SegmentValue::Last, y)],
                    colour.stroke_width(2),
                ))?;
                if text {
                    s.label(format!("{name} {y:.3}")).legend(legend_line(colour));
                }
            }
            for (si, sc) in series.iter().enumerate() {
                let colour = rgb(category_colour(si));
                let pts: Vec<(usize, &Group)> = xs
                    .iter()
                    .enumerate()
                    .filter_map(|(i, x)| {
                        groups
                            .iter()
                            .find(|g| {
                                matches(g, sc)
                                    && x_axis
                                        .as_ref()
                                        .is_none_or(|a| value_of(&g.coords, a) == Some(x))
                            })
                            .map(|g| (i, *g))
                    })
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                let band = |g: &Group| g.one_shot.half_width.unwrap_or(0.0);
                let mut poly: Vec<(SegmentValue<usize>, f64)> = pts
                    .iter()
                    .map(|(i, g)| (SegmentValue::CenterOf(*i), g.one_shot.mean + band(g)))
                    .collect();
                poly.extend(pts.iter().rev().map(|(i, g)| {
                    (SegmentValue::CenterOf(*i), (g.one_shot.mean - band(g)).max(0.0))
                }));
                chart.draw_series(std::iter::once(Polygon::new(poly, colour.mix(0.2).filled())))?;
                let line: Vec<(SegmentValue<usize>, f64)> = pts
                    .iter()
                    .map(|(i, g)| (SegmentValue::CenterOf(*i), g.one_shot.mean))
                    .collect();
                let s = chart.draw_series(LineSeries::new(line.clone(), colour.stroke_width(2)))?;
                if text {
                    let seeds = pts.iter().map(|(_, g)| g.one_shot.n).max().unwrap_or(1);
                    s.label(format!(
                        "{} ({seeds} seed{})",
                        label(sc),
                        if seeds == 1 { "" } else { "s" }
                    ))
                    .legend(legend_line(colour));
                }
                chart.draw_series(line.into_iter().map(|p| Circle::new(p, 4, colour.filled())))?;
            }
            if text {
                icrl_env::shared::plot::draw_legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
            }
        }
        Ok(())
    })?;
    Ok(())
}

fn heatmap(plan: &Plan, report: &Report, pairing: Pairing, path: &Path) -> Result<()> {
    let axes = plan.plot_axes();
    let (row_axis, col_axis) = (&axes[axes.len() - 2], &axes[axes.len() - 1]);
    let (rows, cols) = (axis_values(plan, row_axis), axis_values(plan, col_axis));
    let facets = combinations(plan, &axes[..axes.len() - 2]);
    let groups: Vec<&Group> =
        report.groups.iter().filter(|g| g.split == Split::Test && g.pairing == pairing).collect();
    let values: Vec<f64> = groups.iter().map(|g| g.one_shot.mean).collect();
    let (lo, hi) =
        values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 1e-3, lo + 1e-3) };
    let side = 460u32;
    let (w, h) = (side * facets.len().max(1) as u32, side + 20);
    icrl_env::shared::plot::draw_png(w, h, path, |root, text| {
        let panels = root.split_evenly((1, facets.len().max(1)));
        for (panel, facet) in panels.iter().zip(facets.iter()) {
            let mut b = ChartBuilder::on(panel);
            b.margin(12).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text {
                60
            } else {
                5
            });
            if text {
                b.caption(format!("held-out one-shot, {}", label(facet)), ("sans-serif", 16));
            }
            let mut chart = b.build_cartesian_2d(
                (0..cols.len() - 1).into_segmented(),
                (0..rows.len() - 1).into_segmented(),
            )?;
            let (cn, rn) = (cols.clone(), rows.clone());
            let xf = move |v: &SegmentValue<usize>| {
                if let SegmentValue::CenterOf(i) = v {
                    cn.get(*i).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            };
            let yf = move |v: &SegmentValue<usize>| {
                if let SegmentValue::CenterOf(i) = v {
                    rn.get(*i).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            };
            let mut mesh = chart.configure_mesh();
            mesh.disable_mesh()
                .x_label_formatter(&xf)
                .y_label_formatter(&yf)
                .x_labels(cols.len() + 1)
                .y_labels(rows.len() + 1);
            if text {
                mesh.x_desc(col_axis.as_str()).y_desc(row_axis.as_str());
            }
            mesh.draw()?;
            for (ri, r) in rows.iter().enumerate() {
                for (ci, c) in cols.iter().enumerate() {
                    let cell = [(row_axis.clone(), r.clone()), (col_axis.clone(), c.clone())];
                    let g = groups.iter().find(|g| matches(g, facet) && matches(g, &cell.to_vec()));
                    let (x0, x1, y0, y1) = (
                        SegmentValue::Exact(ci),
                        SegmentValue::Exact(ci + 1),
                        SegmentValue::Exact(ri),
                        SegmentValue::Exact(ri + 1),
                    );
                    let (fill, caption, dark) = match g {
                        Some(g) => {
                            let t = ((g.one_shot.mean - lo) / (hi - lo)) as f32;
                            let fill = ViridisRGB.get_color(t);
                            let ci = g
                                .one_shot
                                .half_width
                                .map_or(String::new(), |h| format!("\n± {h:.3}"));
                            (fill, format!("{:.3}{ci}", g.one_shot.mean), t < 0.6)
                        }
                        None => (RGBColor(220, 220, 220), "n/a".to_string(), false),
                    };
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(x0, y0), (x1, y1)],
                        fill.filled(),
                    )))?;
                    if text {
                        let colour = if dark { WHITE } else { BLACK };
                        for (li, line) in caption.lines().enumerate() {
                            let style = ("sans-serif", 15).into_font().color(&colour).pos(
                                plotters::style::text_anchor::Pos::new(
                                    plotters::style::text_anchor::HPos::Center,
                                    plotters::style::text_anchor::VPos::Center,
                                ),
                            );
                            let (px, py) = chart.backend_coord(&(
                                SegmentValue::CenterOf(ci),
                                SegmentValue::CenterOf(ri),
                            ));
                            root.draw(&Text::new(
                                line.to_string(),
                                (
                                    px,
                                    py + 16 * li as i32 - 8 * (caption.lines().count() as i32 - 1),
                                ),
                                style,
                            ))?;
                        }
                    }
                }
            }
        }
        Ok(())
    })?;
    Ok(())
}

fn curves(plan: &Plan, finished: &Finished, path: &Path) -> Result<()> {
    let mut colours = PointColours::new(plan);
    let max_step = max_step(finished);
    let ymax = finished
        .iter()
        .flat_map(|(_, s)| s.curve.iter().flat_map(|r| [r.test_one_shot, r.train_one_shot]))
        .fold(0.01f64, f64::max)
        .min(1.0)
        * 1.1;
    two_panels(
        path,
        |what| format!("{what} one-shot during training (closed loop)"),
        |pi, b, text| {
            let mut chart = b.build_cartesian_2d(0f64..max_step, 0f64..ymax)?;
            let mut mesh = chart.configure_mesh();
            if text {
                mesh.x_desc("step").y_desc("mean per-step distance");
            }
            mesh.draw()?;
            colours.new_panel();
            for (_, s) in finished {
                let (colour, name) = colours.of(&s.coords);
                let seed_offset = value_of(&s.coords, SEED_AXIS).is_some();
                let pts = s.curve.iter().map(|r| {
                    (r.step as f64, if pi == 0 { r.test_one_shot } else { r.train_one_shot })
                });
                let series = chart.draw_series(LineSeries::new(
                    pts,
                    colour.mix(if seed_offset { 0.8 } else { 1.0 }).stroke_width(2),
                ))?;
                if let (true, Some(name)) = (text, name) {
                    series.label(name).legend(legend_line(colour));
                }
            }
            if text {
                icrl_env::shared::plot::draw_legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
            }
            Ok(())
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bar_axis_follows_the_seeds_not_a_two_seed_interval() {
        // Two seeds at 0.03 and 0.09: their across-seed interval reaches past 0.4.
        let top = bars_axis_top(
            [(0.06, vec![(0.03, 0.002), (0.09, 0.006)]), (0.02, vec![(0.02, 0.001)])].into_iter(),
        );
        assert!((top - 0.096 * 1.15).abs() < 1e-12, "top {top}");
        // With no seeds recorded, the group's mean sets it.
        assert!((bars_axis_top([(0.5, vec![])].into_iter()) - 0.575).abs() < 1e-12);
    }
}
