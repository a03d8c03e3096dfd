//! The comparison of [`crate::report::icrl_vs_maml`] as a figure.

use std::path::Path;

use plotters::prelude::*;

use crate::error::Result;
use crate::report::icrl_vs_maml::{Comparison, Point};

/// Draws the comparison: distance (with 95% intervals) against demonstrated
/// episodes on a log2 axis (0 drawn at the left edge).
pub fn plot_comparison(c: &Comparison, path: &Path) -> Result<()> {
    let (w, h) = (800u32, 500u32);
    // x position: 0 episodes at -1, then log2(e).
    let xpos = |e: usize| if e == 0 { -1.0 } else { (e as f64).log2() };
    let all: Vec<&Point> = c.icrl.iter().chain(&c.maml).chain(&c.maml_one_pass).collect();
    let xmax = all.iter().map(|p| xpos(p.x)).fold(1.0, f64::max) + 0.5;
    let ymax =
        all.iter().map(|p| p.distance.mean + p.distance.half_width).fold(0.05, f64::max) * 1.15;
    icrl_env::shared::plot::draw_png(w, h, path, |root, text| {
        let mut b = ChartBuilder::on(root);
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
        let mut chart = b.build_cartesian_2d(-1.5f64..xmax, 0f64..ymax)?;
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
        mesh.draw()?;
        let fixed = format!("MAML, {} steps", c.adapt.steps);
        let pass = format!("MAML, one pass ({} episodes a step)", c.adapt.batch_episodes);
        let curves = [
            (fixed.as_str(), RGBColor(30, 90, 200), &c.maml),
            (pass.as_str(), RGBColor(120, 170, 240), &c.maml_one_pass),
            ("ICRL", RGBColor(210, 40, 30), &c.icrl),
        ];
        for (name, colour, pts) in curves {
            let s = chart.draw_series(LineSeries::new(
                pts.iter().map(|p| (xpos(p.x), p.distance.mean)),
                colour.stroke_width(2),
            ))?;
            if text {
                s.label(name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            }
            chart.draw_series(pts.iter().map(|p| {
                let (x, m, hw) = (xpos(p.x), p.distance.mean, p.distance.half_width);
                ErrorBar::new_vertical(x, m - hw, m, m + hw, colour.filled(), 8)
            }))?;
            chart.draw_series(
                pts.iter().map(|p| Circle::new((xpos(p.x), p.distance.mean), 4, colour.filled())),
            )?;
        }
        for (name, r) in &c.references {
            if name != "mean" {
                continue;
            }
            let grey = RGBColor(110, 110, 110);
            let s = chart.draw_series(LineSeries::new(
                [(-1.5, r.mean), (xmax, r.mean)],
                grey.stroke_width(1),
            ))?;
            if text {
                s.label("mean baseline").legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(1))
                });
            }
        }
        if text {
            icrl_env::shared::plot::draw_legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        }
        Ok(())
    })?;
    Ok(())
}
