//! The training curves as a PNG: closed-loop distance against step for
//! train / test x zero-shot / one-shot.

use std::path::Path;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::metrics::EvalRecord;

pub use icrl_env::shared::plot::ensure_font;

/// Reads the evaluation records of a `metrics.jsonl`.
pub fn read_records(metrics: &Path) -> Result<Vec<EvalRecord>> {
    let text = icrl_env::shared::io::read_text_bounded(
        metrics,
        icrl_env::shared::io::FileKind::Metrics,
    )
    .map_err(|e| Error::File { path: metrics.display().to_string(), reason: e.to_string() })?;
    Ok(text.lines().filter_map(|l| serde_json::from_str::<EvalRecord>(l).ok()).collect())
}

/// Draws `curves.png` from `metrics.jsonl` (written atomically).
pub fn plot_curves(metrics: &Path, out: &Path) -> Result<()> {
    let recs = read_records(metrics)?;
    if recs.is_empty() {
        return Err(Error::Export("no evaluation records to plot".into()));
    }
    let (w, h) = (800u32, 500u32);
    icrl_env::shared::plot::draw_png(w, h, out, |root, text| {
        let max_step = recs.iter().map(|r| r.step).max().unwrap_or(1) as f64;
        let ymax = recs
            .iter()
            .flat_map(|r| [r.train_zero_shot, r.train_one_shot, r.test_zero_shot, r.test_one_shot])
            .fold(0.05f64, f64::max)
            * 1.1;
        let mut b = ChartBuilder::on(root);
        b.margin(15).x_label_area_size(if text { 35 } else { 5 }).y_label_area_size(if text {
            50
        } else {
            5
        });
        if text {
            b.caption("closed-loop mean per-step distance", ("sans-serif", 20));
        }
        let mut chart = b.build_cartesian_2d(0f64..max_step, 0f64..ymax)?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("step").y_desc("distance");
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw()?;
        let series: [(&str, RGBColor, fn(&EvalRecord) -> f64); 4] = [
            ("train zero-shot", RGBColor(120, 160, 230), |r| r.train_zero_shot),
            ("train one-shot", RGBColor(20, 60, 200), |r| r.train_one_shot),
            ("test zero-shot", RGBColor(240, 150, 120), |r| r.test_zero_shot),
            ("test one-shot", RGBColor(200, 30, 20), |r| r.test_one_shot),
        ];
        for (name, colour, f) in series {
            let s = chart.draw_series(LineSeries::new(
                recs.iter().map(|r| (r.step as f64, f(r))),
                colour.stroke_width(2),
            ))?;
            if text {
                s.label(name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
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
