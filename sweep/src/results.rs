//! A sweep's results folder (`docs/results/<name>/`): `summary.csv` and
//! `summary.json` from the [`crate::report`], then the [`crate::figures`].

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::plan::Plan;
use crate::report::{build, to_csv, Report};

/// Writes `summary.csv`, `summary.json` and the figures, each atomically;
/// returns the report and the files written.
pub fn write(plan: &Plan) -> Result<(Report, Vec<PathBuf>)> {
    let (report, finished) = build(plan)?;
    let dir = plan.results_dir();
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let csv_path = dir.join("summary.csv");
    icrl_env::shared::io::write_atomic(&csv_path, &to_csv(plan, &report)?)?;
    let json_path = dir.join("summary.json");
    icrl_env::shared::io::write_atomic(
        &json_path,
        (serde_json::to_string_pretty(&report).expect("the report serialises") + "\n").as_bytes(),
    )?;
    let mut written = vec![csv_path, json_path];
    written.extend(crate::figures::draw_all(plan, &report, &finished, &dir)?);
    Ok((report, written))
}
