//! A user's own drawing as a task: read it from a stroke file, an SVG file or a
//! JSON list of strokes, normalise it into the canvas like an Omniglot drawing,
//! and build a demo file from it (the expert demonstrates it under some
//! dynamics; the query is the same drawing, or another one, under the same
//! dynamics).
//!
//! ## Formats
//! - Omniglot's stroke format (`START`, `x,y,t` lines with y upward, `BREAK`),
//!   read by the same parser as the loader ([`crate::data::stroke_file`]).
//! - SVG: every path, line, polyline and polygon, each subpath a stroke
//!   (see `svg.rs` for what is refused).
//! - JSON: `[[[x, y], ...], ...]`, a list of strokes of points, or
//!   `{"strokes": [...]}` holding that list; y downward as in images and SVG.
//!
//! ## Normalisation
//! A drawing's own position and scale carry no meaning (a stroke file is in
//! pixels, an SVG in whatever units its editor used), so every drawing is
//! scaled uniformly until the longer side of its bounding box is
//! [`NORMALISED_EXTENT`] of the canvas, and its bounding box is centred on the
//! canvas centre (0.5, 0.5), y downward. Omniglot's 4840 drawings span a
//! median 0.60 of the canvas on their longer side (90% within 0.42-0.80), so a
//! user's drawing looks like theirs to the model. Then it is resampled to the
//! horizon like any drawing ([`Drawing::resample`]).

#[cfg(feature = "svg")]
mod path_data;
#[cfg(feature = "svg")]
mod svg;
#[cfg(feature = "svg")]
mod transform;

/// The deepest nesting of SVG elements read (deeper files are refused).
#[cfg(feature = "svg")]
pub use svg::MAX_DEPTH as SVG_MAX_DEPTH;

use std::path::Path;

use crate::data::demo_file::DemoFile;
use crate::data::stroke_file;
use crate::error::{Error, Result};
use crate::world::drawing::Drawing;
use crate::world::geometry::Dynamics;
use crate::world::stroke_env::EnvConfig;
use crate::world::task::{DrawingId, Task};

/// The longer side of a normalised drawing's bounding box, in canvas units:
/// the median of Omniglot's drawings.
pub const NORMALISED_EXTENT: f64 = 0.6;

/// Largest accepted |coordinate| in a drawing file, in its own units: beyond
/// this a file is taken to be broken rather than drawn.
pub const MAX_ABS_COORDINATE: f64 = 1e9;

/// The file formats a drawing can come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DrawingFormat {
    /// Omniglot's stroke format.
    StrokeFile,
    /// An SVG document.
    Svg,
    /// A JSON list of strokes.
    Json,
}

impl DrawingFormat {
    /// The format of a file, from its extension (`.txt`, `.svg`, `.json`) or,
    /// without one of those, from its first characters. None when neither tells.
    pub fn detect(path: &Path, text: &str) -> Option<DrawingFormat> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("svg") => return Some(DrawingFormat::Svg),
            Some("json") => return Some(DrawingFormat::Json),
            Some("txt") => return Some(DrawingFormat::StrokeFile),
            _ => {}
        }
        let head = text.trim_start_matches('\u{feff}').trim_start();
        if head.starts_with('<') {
            Some(DrawingFormat::Svg)
        } else if head.starts_with('[') || head.starts_with('{') {
            Some(DrawingFormat::Json)
        } else if head.starts_with("START") {
            Some(DrawingFormat::StrokeFile)
        } else {
            None
        }
    }
}

/// Reads a drawing file and normalises it into the canvas.
pub fn read_drawing(path: impl AsRef<Path>) -> Result<Drawing> {
    let path = path.as_ref();
    let bytes = crate::shared::io::read_bounded(path, crate::shared::io::FileKind::Drawing)
        .map_err(|e| Error::io(path, e))?;
    let name = path.display().to_string();
    let text = String::from_utf8(bytes)
        .map_err(|_| bad(&name, "not UTF-8 text (a stroke file, SVG or JSON is expected)"))?;
    let format = DrawingFormat::detect(path, &text)
        .ok_or_else(|| bad(&name, "nothing parseable: expected a stroke file (START ... BREAK), an SVG document or a JSON list of strokes"))?;
    parse_drawing(&text, format, &name)
}

/// Parses a drawing in `format` and normalises it into the canvas. `name`
/// names the source in errors.
pub fn parse_drawing(text: &str, format: DrawingFormat, name: &str) -> Result<Drawing> {
    let strokes = match format {
        DrawingFormat::StrokeFile => {
            // Omniglot's y is upward; the canvas's (like SVG's) downward.
            let motor = stroke_file::parse(text, name)?;
            motor.iter().map(|s| s.iter().map(|p| [p.x, -p.y]).collect()).collect()
        }
        #[cfg(feature = "svg")]
        DrawingFormat::Svg => svg::strokes(text).map_err(|r| bad(name, &r))?,
        #[cfg(not(feature = "svg"))]
        DrawingFormat::Svg => {
            return Err(bad(name, "reading SVG drawings needs icrl-env's `svg` feature"))
        }
        DrawingFormat::Json => json_strokes(text).map_err(|r| bad(name, &r))?,
    };
    normalise(&strokes, name)
}

/// Strokes from JSON: a list of strokes, or an object with a `strokes` list.
fn json_strokes(text: &str) -> std::result::Result<Vec<Vec<[f64; 2]>>, String> {
    #[derive(serde::Deserialize)]
    #[serde(untagged)]
    enum Strokes {
        List(Vec<Vec<[f64; 2]>>),
        Object { strokes: Vec<Vec<[f64; 2]>> },
    }
    match serde_json::from_str::<Strokes>(text) {
        Ok(Strokes::List(s) | Strokes::Object { strokes: s }) => Ok(s),
        Err(e) => {
            // The untagged error says nothing useful; name the JSON problem if there is one.
            let syntax = serde_json::from_str::<serde_json::Value>(text).err();
            Err(match syntax {
                Some(e) => format!("not valid JSON: {e}"),
                None => format!("expected [[[x, y], ...], ...] (a list of strokes of points) or {{\"strokes\": [...]}}: {e}"),
            })
        }
    }
}

/// Scales and centres strokes (in their own units, y downward) into the canvas:
/// the longer side of the bounding box becomes [`NORMALISED_EXTENT`], its centre
/// the canvas centre. Empty strokes are dropped. Refuses a drawing with no
/// points, a single point, all points on one spot, or a coordinate that is not
/// finite or beyond [`MAX_ABS_COORDINATE`].
pub fn normalise(strokes: &[Vec<[f64; 2]>], name: &str) -> Result<Drawing> {
    let kept: Vec<&Vec<[f64; 2]>> = strokes.iter().filter(|s| !s.is_empty()).collect();
    let points: Vec<[f64; 2]> = kept.iter().flat_map(|s| s.iter().copied()).collect();
    if points.is_empty() {
        return Err(bad(name, "the drawing is empty (no points)"));
    }
    if let Some(p) = points.iter().find(|p| !(p[0].is_finite() && p[1].is_finite())) {
        return Err(bad(name, &format!("a coordinate is not a finite number: {p:?}")));
    }
    if let Some(p) =
        points.iter().find(|p| p[0].abs() > MAX_ABS_COORDINATE || p[1].abs() > MAX_ABS_COORDINATE)
    {
        return Err(bad(
            name,
            &format!("a coordinate is absurdly large ({p:?}; the limit is {MAX_ABS_COORDINATE:e})"),
        ));
    }
    if points.len() == 1 {
        return Err(bad(name, "the drawing is a single point: a character needs a stroke"));
    }
    let (lo, hi) =
        points.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), p| {
            ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
        });
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let magnitude = lo.iter().chain(&hi).fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    if extent <= 1e-9 * magnitude || extent < 1e-12 {
        return Err(bad(name, "every point is on the same spot: the drawing has no extent"));
    }
    let scale = NORMALISED_EXTENT / extent;
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let strokes = kept
        .iter()
        .map(|s| {
            s.iter()
                .map(|p| {
                    [
                        (0.5 + (p[0] - centre[0]) * scale) as f32,
                        (0.5 + (p[1] - centre[1]) * scale) as f32,
                    ]
                })
                .collect()
        })
        .collect();
    Ok(Drawing { strokes })
}

/// Parses a dynamics specification `rotation=R,shear=S,zoom=Z,shift=X:Y`: the
/// rotation in degrees, the shear factor, the zoom factor (1 = none) and the
/// shift in canvas units; missing keys keep the identity's value.
pub fn parse_dynamics(spec: &str) -> Result<Dynamics> {
    let mut d = Dynamics::IDENTITY;
    let bad = |reason: String| Error::Config(format!("dynamics {spec:?}: {reason}"));
    let number = |key: &str, v: &str| -> Result<f32> {
        v.trim()
            .parse::<f32>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| bad(format!("{key} must be a finite number, got {v:?}")))
    };
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (key, value) = part
            .split_once('=')
            .ok_or_else(|| bad(format!("expected key=value, found {part:?}")))?;
        match key.trim() {
            "rotation" => d.rotation = number("rotation", value)?.to_radians(),
            "shear" => d.shear = number("shear", value)?,
            "zoom" => d.zoom = number("zoom", value)?,
            "shift" => {
                let (x, y) = value
                    .split_once(':')
                    .ok_or_else(|| bad(format!("shift must be X:Y, got {value:?}")))?;
                d.shift = [number("shift x", x)?, number("shift y", y)?];
            }
            other => {
                return Err(bad(format!("unknown key {other:?} (rotation, shear, zoom, shift)")))
            }
        }
    }
    if !(d.zoom > 0.0) {
        return Err(bad(format!("zoom must be positive, got {}", d.zoom)));
    }
    Ok(d)
}

/// The dynamics of a user's demo: parsed from `spec` when given, else drawn
/// from `seed` with `augment`'s ranges, as a task's are.
pub fn dynamics_or_sampled(
    spec: Option<&str>,
    augment: &crate::world::task::AugmentConfig,
    seed: u64,
) -> Result<Dynamics> {
    use rand::SeedableRng;
    match spec {
        Some(s) => parse_dynamics(s),
        None => Ok(augment.sample_dynamics(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed))),
    }
}

/// A demo file from a user's drawing: the expert demonstrates `demo` under
/// `dynamics` (with the stroke noise of `cfg`), and the query is `query` (the
/// same drawing when None) under the same dynamics, its target known. `seed`
/// draws the noise of the goal images and the demonstration.
pub fn demo_from_drawings(
    demo: &Drawing,
    query: Option<&Drawing>,
    dynamics: Dynamics,
    cfg: &EnvConfig,
    seed: u64,
    description: String,
) -> Result<DemoFile> {
    cfg.validate()?;
    let demo_task = Task::new(DrawingId::External, demo.resample(cfg.horizon)?, dynamics)?;
    let query_task = match query {
        Some(q) => Task::new(DrawingId::External, q.resample(cfg.horizon)?, dynamics)?,
        None => demo_task.clone(),
    };
    DemoFile::from_tasks(&[demo_task, query_task], cfg, seed, description)
}

fn bad(name: &str, reason: &str) -> Error {
    Error::BadDrawingFile { path: name.to_string(), reason: reason.to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalised_drawings_are_centred_and_sized_like_omniglot() {
        let d = normalise(
            &[vec![[100.0, 100.0], [300.0, 100.0]], vec![[200.0, 0.0], [200.0, 50.0]]],
            "m",
        )
        .unwrap();
        let pts: Vec<[f32; 2]> = d.strokes.concat();
        let xs: Vec<f32> = pts.iter().map(|p| p[0]).collect();
        let ys: Vec<f32> = pts.iter().map(|p| p[1]).collect();
        let (w, h) = (
            xs.iter().cloned().fold(f32::MIN, f32::max)
                - xs.iter().cloned().fold(f32::MAX, f32::min),
            ys.iter().cloned().fold(f32::MIN, f32::max)
                - ys.iter().cloned().fold(f32::MAX, f32::min),
        );
        assert!((w - 0.6).abs() < 1e-6 && (h - 0.3).abs() < 1e-6, "{w} {h}");
        assert!((pts[0][0] - 0.2).abs() < 1e-6 && (pts[0][1] - 0.65).abs() < 1e-6, "{:?}", pts[0]);
        // Position and scale of the input do not matter.
        let shifted = normalise(
            &[vec![[1e6 + 1.0, 5.0], [1e6 + 3.0, 5.0]], vec![[1e6 + 2.0, 4.0], [1e6 + 2.0, 4.5]]],
            "m",
        )
        .unwrap();
        for (a, b) in d.strokes.concat().iter().zip(shifted.strokes.concat()) {
            assert!((a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5);
        }
    }

    #[test]
    fn degenerate_drawings_are_refused_with_a_reason() {
        for (strokes, needle) in [
            (vec![], "empty"),
            (vec![vec![]], "empty"),
            (vec![vec![[1.0, 1.0]]], "single point"),
            (vec![vec![[1.0, 1.0], [1.0, 1.0]], vec![[1.0, 1.0]]], "same spot"),
            (vec![vec![[f64::NAN, 1.0], [2.0, 2.0]]], "not a finite"),
            (vec![vec![[1e300, 1.0], [2.0, 2.0]]], "absurdly large"),
        ] {
            let e = normalise(&strokes, "f").unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains('f'), "{strokes:?}: {e}");
        }
    }

    #[cfg(feature = "svg")]
    #[test]
    fn the_three_formats_give_the_same_drawing() {
        // An L: down, then right; y downward in SVG and JSON, upward in the stroke file.
        let stroke = "START\n10,-10,0\n10,-60,10\n40,-60,20\nBREAK\n";
        let svg = r#"<svg xmlns="http://www.w3.org/2000/svg"><path d="M10 10 V60 H40"/></svg>"#;
        let json = "[[[10, 10], [10, 60], [40, 60]]]";
        let a = parse_drawing(stroke, DrawingFormat::StrokeFile, "a.txt").unwrap();
        let b = parse_drawing(svg, DrawingFormat::Svg, "b.svg").unwrap();
        let c = parse_drawing(json, DrawingFormat::Json, "c.json").unwrap();
        let c2 = parse_drawing(
            r#"{"strokes": [[[10, 10], [10, 60], [40, 60]]]}"#,
            DrawingFormat::Json,
            "c.json",
        )
        .unwrap();
        assert_eq!(a, b);
        assert_eq!(b, c);
        assert_eq!(c, c2);
        // The L's corner is at the bottom left of the canvas's middle.
        assert!(a.strokes[0][1][1] > a.strokes[0][0][1], "y grows downward");
    }

    #[test]
    fn formats_are_detected_from_the_extension_or_the_content() {
        let p = Path::new;
        assert_eq!(DrawingFormat::detect(p("x.SVG"), ""), Some(DrawingFormat::Svg));
        assert_eq!(DrawingFormat::detect(p("x"), "  <svg/>"), Some(DrawingFormat::Svg));
        assert_eq!(DrawingFormat::detect(p("x.data"), "[[[0,0]]]"), Some(DrawingFormat::Json));
        assert_eq!(DrawingFormat::detect(p("x"), "START\n"), Some(DrawingFormat::StrokeFile));
        assert_eq!(DrawingFormat::detect(p("x"), "hello"), None);
        let e = parse_drawing("[1, 2", DrawingFormat::Json, "j").unwrap_err().to_string();
        assert!(e.contains("not valid JSON"), "{e}");
        let e =
            parse_drawing(r#"{"points": []}"#, DrawingFormat::Json, "j").unwrap_err().to_string();
        assert!(e.contains("a list of strokes"), "{e}");
        let e = parse_drawing("[[[NaN, 1]]]", DrawingFormat::Json, "j").unwrap_err().to_string();
        assert!(e.contains("not valid JSON"), "{e}");
    }

    #[test]
    fn dynamics_specs_parse_with_degrees_and_refuse_nonsense() {
        let d = parse_dynamics("rotation=90, shear=0.1,zoom=1.2,shift=0.05:-0.02").unwrap();
        assert!((d.rotation - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!((d.shear, d.zoom, d.shift), (0.1, 1.2, [0.05, -0.02]));
        assert_eq!(parse_dynamics("").unwrap(), Dynamics::IDENTITY);
        for (s, needle) in [
            ("zoom=0", "positive"),
            ("tilt=3", "unknown key"),
            ("shift=1", "X:Y"),
            ("rotation=nan", "finite"),
            ("rotation", "key=value"),
        ] {
            let e = parse_dynamics(s).unwrap_err().to_string();
            assert!(e.contains(needle), "{s}: {e}");
        }
    }

    #[test]
    fn a_user_drawing_becomes_a_demo_the_expert_writes() {
        let demo =
            parse_drawing("[[[0, 0], [10, 10]], [[10, 0], [0, 10]]]", DrawingFormat::Json, "x")
                .unwrap();
        let query =
            parse_drawing("[[[0, 0], [0, 10], [10, 10]]]", DrawingFormat::Json, "l").unwrap();
        let dyn_ = parse_dynamics("rotation=30,zoom=1.1").unwrap();
        let cfg = EnvConfig::default();
        let f = demo_from_drawings(&demo, Some(&query), dyn_, &cfg, 3, "test".into()).unwrap();
        f.validate().unwrap();
        assert_eq!(f.query.dynamics, dyn_);
        let target = f.query.target.as_ref().unwrap();
        assert_eq!(target.points, query.resample(cfg.horizon).unwrap().points);
        // The demonstration lands near the demo drawing (stroke noise only).
        let want = demo.resample(cfg.horizon).unwrap().points;
        let err = f
            .demonstration
            .pens
            .iter()
            .zip(&want)
            .map(|(a, b)| crate::world::geometry::distance(*a, *b))
            .fold(0f32, |m, d| if d.is_nan() || d > m { d } else { m });
        assert!(err < 0.05, "{err}");
        // Same seed, same file.
        assert_eq!(
            f,
            demo_from_drawings(&demo, Some(&query), dyn_, &cfg, 3, "test".into()).unwrap()
        );
    }
}
