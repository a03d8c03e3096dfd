//! The learning curve from reward alone as a figure: distance against attempt
//! number, one line per model or reference policy, with 95% intervals.

use std::path::Path;

use icrl_env::Interval;
use plotters::prelude::*;

use crate::error::{Error, Result};

/// One line of the figure.
#[derive(Debug, Clone)]
pub struct CurveLine {
    /// The legend's label.
    pub label: String,
    /// Attempt 1, 2, ...: the distance with its interval.
    pub points: Vec<Interval>,
    /// A reference policy (drawn dashed and thin) rather than a model.
    pub reference: bool,
}

/// Draws `lines` into a PNG at `path` (atomically), titled `title`.
pub fn plot_attempt_curves(lines: &[CurveLine], title: &str, path: &Path) -> Result<()> {
    let (w, h) = (820u32, 520u32);
    let attempts = lines.iter().map(|l| l.points.len()).max().unwrap_or(0).max(1);
    let top = lines
        .iter()
        .flat_map(|l| &l.points)
        .map(|i| i.mean + i.half_width)
        .filter(|v| v.is_finite())
        .fold(0.05f64, f64::max)
        * 1.1;
    icrl_env::shared::plot::draw_png(w, h, path, |root, text| {
        let mut b = ChartBuilder::on(root);
        b.margin(15).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text {
            60
        } else {
            5
        });
        if text {
            b.caption(title, ("sans-serif", 18));
        }
        let mut chart = b.build_cartesian_2d(0.7f64..attempts as f64 + 0.3, 0f64..top)?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("attempt (1 = zero-shot; each after the ones before and their rewards)")
                .y_desc("mean per-step distance (closed loop)")
                .x_labels(attempts)
                .x_label_formatter(&|v| format!("{}", v.round()));
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw()?;
        let (mut model_i, mut ref_i) = (0usize, 0usize);
        for line in lines {
            let (r, g, bl) = if line.reference {
                ref_i += 1;
                // Greys and muted tones for the references, the palette for models.
                [(90, 90, 90), (150, 110, 60), (160, 160, 160), (110, 140, 170)][(ref_i - 1) % 4]
            } else {
                model_i += 1;
                icrl_env::shared::plot::category_colour(model_i - 1)
            };
            let colour = RGBColor(r, g, bl);
            let width = if line.reference { 1 } else { 2 };
            let pts: Vec<(f64, f64)> =
                line.points.iter().enumerate().map(|(k, i)| ((k + 1) as f64, i.mean)).collect();
            let series =
                chart.draw_series(LineSeries::new(pts.clone(), colour.stroke_width(width)))?;
            if text {
                series.label(line.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(width))
                });
            }
            chart.draw_series(line.points.iter().enumerate().map(|(k, i)| {
                let x = (k + 1) as f64;
                ErrorBar::new_vertical(
                    x,
                    i.mean - i.half_width,
                    i.mean,
                    i.mean + i.half_width,
                    colour.filled(),
                    8,
                )
            }))?;
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        }
        if text {
            icrl_env::shared::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        Ok(())
    })
    .map_err(Error::from)
}

/// The lines of an attempts evaluation: the model's curve (labelled
/// `model_label`) first, then the references' (a reference that begins with
/// the model's own attempt, `<model> then ...`, names it `model_label` too).
pub fn lines_of(curves: &[icrl_env::AttemptCurve], model_label: &str) -> Vec<CurveLine> {
    let model = curves.first().map(|c| format!("{} then ", c.policy));
    curves
        .iter()
        .enumerate()
        .map(|(i, c)| CurveLine {
            label: match model.as_deref().and_then(|m| c.policy.strip_prefix(m)) {
                _ if i == 0 => model_label.to_string(),
                Some(rest) => format!("{model_label} then {rest}"),
                None => c.policy.clone(),
            },
            points: c.distance.clone(),
            reference: i > 0,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_of_the_curves() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.png");
        let iv = |m: f64| Interval { mean: m, half_width: 0.01, n: 10 };
        let lines = vec![
            CurveLine { label: "model".into(), points: vec![iv(0.24), iv(0.2)], reference: false },
            CurveLine { label: "mean".into(), points: vec![iv(0.25), iv(0.25)], reference: true },
        ];
        plot_attempt_curves(&lines, "test", &path).unwrap();
        let img = image::open(&path).unwrap();
        assert_eq!((img.width(), img.height()), (820, 520));
        // A NaN point does not break the axis range.
        let nan =
            vec![CurveLine { label: "x".into(), points: vec![iv(f64::NAN)], reference: false }];
        plot_attempt_curves(&nan, "nan", &path).unwrap();
    }

    #[test]
    fn a_reference_after_the_models_attempt_takes_the_models_label() {
        let curve = |policy: &str| icrl_env::AttemptCurve {
            policy: policy.into(),
            distance: vec![],
            success: vec![],
            per_task: vec![],
        };
        let curves = [curve("tiny"), curve("mean"), curve("tiny then reward-continuity")];
        let labels: Vec<String> = lines_of(&curves, "own").into_iter().map(|l| l.label).collect();
        assert_eq!(labels, ["own", "mean", "own then reward-continuity"]);
    }
}
