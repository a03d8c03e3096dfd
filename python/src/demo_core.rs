//! `make_demo_json`: a demo file from a user's drawing, as `icrl-env demo
//! --strokes` writes it.

use icrl_env::data::user_drawing::{
    demo_from_drawings, dynamics_or_sampled, normalise, read_drawing,
};
use icrl_env::{Drawing, EnvConfig};
use pyo3::prelude::*;

use crate::errors::{env_error, guarded, value_error};

/// A drawing given from Python: a file path, or strokes of points (y downward).
#[derive(FromPyObject)]
pub enum DrawingSource {
    /// A stroke file, SVG or JSON file.
    Path(std::path::PathBuf),
    /// `[[(x, y), ...], ...]`.
    Strokes(Vec<Vec<[f64; 2]>>),
}

fn drawing(source: DrawingSource, name: &str) -> PyResult<Drawing> {
    match source {
        DrawingSource::Path(p) => read_drawing(&p),
        DrawingSource::Strokes(s) => normalise(&s, name),
    }
    .map_err(env_error)
}

/// The demo file's JSON. `dynamics` is a spec (`rotation=DEG,shear=S,zoom=Z,
/// shift=X:Y`); None draws them from `seed` with `config_json`'s augmentations.
#[pyfunction]
#[pyo3(signature = (strokes, config_json, seed, dynamics=None, query=None))]
pub fn make_demo_json(
    strokes: DrawingSource,
    config_json: &str,
    seed: u64,
    dynamics: Option<&str>,
    query: Option<DrawingSource>,
) -> PyResult<String> {
    guarded(|| {
        let cfg: EnvConfig = serde_json::from_str(config_json)
            .map_err(|e| value_error(format!("environment settings: {e}")))?;
        cfg.validate().map_err(env_error)?;
        let demo = drawing(strokes, "the strokes")?;
        let query = query.map(|q| drawing(q, "the query strokes")).transpose()?;
        let dynamics = dynamics_or_sampled(dynamics, &cfg.augment, seed).map_err(env_error)?;
        let description =
            format!("a drawing given from Python, dynamics {dynamics:?}, noise seed {seed}");
        let file = demo_from_drawings(&demo, query.as_ref(), dynamics, &cfg, seed, description)
            .map_err(env_error)?;
        Ok(file.to_json())
    })
}
