//! The paper's Figure 8 comparison: held-out distance against the number of
//! demonstrated episodes, for MAML adapting by gradient steps (0 to 256
//! episodes) and for the ICRL transformer reading them in context (0 and 1,
//! what its context holds). Every point is the same trial episode of the same
//! tasks ([`icrl_env::evaluate_demos`]), with a 95% interval.

use std::path::Path;

use icrl_env::{evaluate_demos, Interval};
use plotters::prelude::*;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::eval::{task_set, EvalSpec};
use crate::icrl::IcrlPolicy;
use crate::maml::{AdaptConfig, MamlPolicy};

/// One point of a curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Point {
    /// Demonstrated episodes (or, in [`adaptation_curve`], gradient steps).
    pub x: usize,
    /// Trial distance.
    pub distance: Interval,
}

/// The held-out distance of a MAML policy after each number of gradient steps
/// in `steps`, adapting on `episodes` demonstrations of each task.
pub fn adaptation_curve(
    maml: &MamlPolicy,
    spec: &EvalSpec,
    episodes: usize,
    steps: &[usize],
    adapt: AdaptConfig,
) -> Result<Vec<Point>> {
    let set = task_set(maml.info(), spec)?;
    steps
        .iter()
        .map(|&k| {
            let mut agent = maml.agent(AdaptConfig { steps: k, ..adapt });
            Ok(Point {
                x: k,
                distance: evaluate_demos(&mut agent, &set.tasks, episodes, &set.env, spec.seed)?,
            })
        })
        .collect()
}

/// `0, 1, 2, 4, ..` up to `max` (and `max` itself).
pub fn doubling(max: usize) -> Vec<usize> {
    let mut v = vec![0];
    let mut k = 1;
    while k < max {
        v.push(k);
        k *= 2;
    }
    if max > 0 {
        v.push(max);
    }
    v
}

/// The comparison table.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The task set.
    pub spec: EvalSpec,
    /// How MAML adapted.
    pub adapt: AdaptConfig,
    /// ICRL: no demonstration and one.
    pub icrl: Vec<Point>,
    /// MAML: by number of demonstrations, `adapt.steps` gradient steps each.
    pub maml: Vec<Point>,
    /// MAML in one pass over the demonstrations: `ceil(episodes /
    /// batch_episodes)` gradient steps, each demonstration used once (the
    /// paper's "16 steps of 16 episodes" is its 256-episode point).
    pub maml_one_pass: Vec<Point>,
    /// Reference policies on the same trial: the training pool's mean (no
    /// demonstration) and copy (replays one demonstration).
    pub references: Vec<(String, Interval)>,
}

/// Runs both models on the tasks of `spec` (resolved with the ICRL model's
/// training settings) with `0, 1, 2, 4, .., max_episodes` demonstrations for MAML.
pub fn compare(
    icrl: &IcrlPolicy,
    maml: &MamlPolicy,
    spec: &EvalSpec,
    max_episodes: usize,
    adapt: AdaptConfig,
) -> Result<Comparison> {
    if icrl.info().horizon != maml.info().horizon
        || icrl.info().image_size != maml.info().image_size
    {
        return Err(Error::BadInput(format!(
            "the models live in different environments (horizon {} vs {}, image {} vs {})",
            icrl.info().horizon,
            maml.info().horizon,
            icrl.info().image_size,
            maml.info().image_size
        )));
    }
    let set = task_set(icrl.info(), spec)?;
    let mut session = icrl.session();
    let icrl_points = [0, 1]
        .into_iter()
        .map(|e| {
            Ok(Point {
                x: e,
                distance: evaluate_demos(&mut session, &set.tasks, e, &set.env, spec.seed)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let mut agent = maml.agent(adapt);
    let maml_points = doubling(max_episodes)
        .into_iter()
        .map(|e| {
            Ok(Point {
                x: e,
                distance: evaluate_demos(&mut agent, &set.tasks, e, &set.env, spec.seed)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let one_pass = doubling(max_episodes)
        .into_iter()
        .map(|e| {
            let mut agent =
                maml.agent(AdaptConfig { steps: e.div_ceil(adapt.batch_episodes.max(1)), ..adapt });
            Ok(Point {
                x: e,
                distance: evaluate_demos(&mut agent, &set.tasks, e, &set.env, spec.seed)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let mut references = Vec::new();
    for mut p in icrl_env::reference_policies(&set.train, set.pairing, &set.env, set.pool_seed)? {
        let demos = match p.name().as_str() {
            "mean" => 0,
            "copy" => 1,
            _ => continue,
        };
        references
            .push((p.name(), evaluate_demos(p.as_mut(), &set.tasks, demos, &set.env, spec.seed)?));
    }
    Ok(Comparison {
        spec: spec.clone(),
        adapt,
        icrl: icrl_points,
        maml: maml_points,
        maml_one_pass: one_pass,
        references,
    })
}

/// Draws the comparison: distance (with 95% intervals) against demonstrated
/// episodes on a log2 axis (0 drawn at the left edge).
pub fn plot_comparison(c: &Comparison, path: &Path) -> Result<()> {
    let (w, h) = (800u32, 500u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    let err = |e: String| Error::BadInput(format!("plot: {e}"));
    // x position: 0 episodes at -1, then log2(e).
    let xpos = |e: usize| if e == 0 { -1.0 } else { (e as f64).log2() };
    let all: Vec<&Point> = c.icrl.iter().chain(&c.maml).chain(&c.maml_one_pass).collect();
    let xmax = all.iter().map(|p| xpos(p.x)).fold(1.0, f64::max) + 0.5;
    let ymax =
        all.iter().map(|p| p.distance.mean + p.distance.half_width).fold(0.05, f64::max) * 1.15;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let text = icrl_env::plot::ensure_font();
        let mut b = ChartBuilder::on(&root);
        b.margin(15).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text {
            55
        } else {
            5
        });
        if text {
            b.caption(
                format!(
                    "held-out trial distance vs demonstrations ({} tasks, {:?})",
                    c.spec.tasks, c.spec.split
                ),
                ("sans-serif", 20),
            );
        }
        let mut chart =
            b.build_cartesian_2d(-1.5f64..xmax, 0f64..ymax).map_err(|e| err(e.to_string()))?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("demonstrated episodes")
                .y_desc("mean per-step distance (closed loop)")
                .x_label_formatter(&|v| {
                    if *v < -0.5 {
                        "0".into()
                    } else {
                        format!("{}", 2f64.powf(*v).round())
                    }
                })
                .x_labels(12);
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw().map_err(|e| err(e.to_string()))?;
        let fixed = format!("MAML, {} steps", c.adapt.steps);
        let pass = format!("MAML, one pass ({} episodes a step)", c.adapt.batch_episodes);
        let curves = [
            (fixed.as_str(), RGBColor(30, 90, 200), &c.maml),
            (pass.as_str(), RGBColor(120, 170, 240), &c.maml_one_pass),
            ("ICRL", RGBColor(210, 40, 30), &c.icrl),
        ];
        for (name, colour, pts) in curves {
            let s = chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|p| (xpos(p.x), p.distance.mean)),
                    colour.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?;
            if text {
                s.label(name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            }
            chart
                .draw_series(pts.iter().map(|p| {
                    let (x, m, hw) = (xpos(p.x), p.distance.mean, p.distance.half_width);
                    ErrorBar::new_vertical(x, m - hw, m, m + hw, colour.filled(), 8)
                }))
                .map_err(|e| err(e.to_string()))?;
            chart
                .draw_series(
                    pts.iter()
                        .map(|p| Circle::new((xpos(p.x), p.distance.mean), 4, colour.filled())),
                )
                .map_err(|e| err(e.to_string()))?;
        }
        for (name, r) in &c.references {
            if name != "mean" {
                continue;
            }
            let grey = RGBColor(110, 110, 110);
            let s = chart
                .draw_series(LineSeries::new(
                    [(-1.5, r.mean), (xmax, r.mean)],
                    grey.stroke_width(1),
                ))
                .map_err(|e| err(e.to_string()))?;
            if text {
                s.label("mean baseline").legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(1))
                });
            }
        }
        if text {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    icrl_env::plot::write_png(buf, w, h, path)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubling_counts_start_at_zero_and_end_at_max() {
        assert_eq!(doubling(16), vec![0, 1, 2, 4, 8, 16]);
        assert_eq!(doubling(10), vec![0, 1, 2, 4, 8, 10]);
        assert_eq!(doubling(1), vec![0, 1]);
        assert_eq!(doubling(0), vec![0]);
    }
}
