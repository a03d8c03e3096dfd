//! A sweep file expanded into its points, numbered `0..P-1` in a fixed order,
//! each with a readable, stable id built from its overrides and its resolved,
//! validated training configuration. Nothing runs before every point checks.
//!
//! Order: the grid's cartesian product with the first axis outermost, then
//! the `[[point]]` list (`points_mode = "extend"`), or every listed point
//! crossed with the grid (`"cross"`). Ids: `key=value` pairs joined by `,`
//! (`data.n=16,seed=0`), a listed point's id first; keys linked to an axis
//! (`[links]`) take its value without entering the id.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use icrl_trainer::config::ModelKind;
use icrl_trainer::TrainConfig;

use crate::error::{Error, Result};
use crate::spec::{Overrides, PointsMode, SweepFile};

/// The config key whose values are seeds: the report aggregates across it.
pub const SEED_AXIS: &str = "seed";

/// The coordinate name of a listed (`[[point]]`) point's id.
pub const POINT_AXIS: &str = "point";

/// One point of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// Its number in the plan (the scheduler's array index).
    pub index: usize,
    /// Its readable, stable name (file names, tables).
    pub id: String,
    /// Where it sits: `(axis, value label)`, the listed point's id as axis `point`.
    pub coords: Vec<(String, String)>,
    /// Every override on top of the base, in the order applied.
    pub overrides: Overrides,
    /// The resolved, validated configuration it trains.
    pub config: TrainConfig,
}

/// A sweep file, checked and expanded.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The file as written.
    pub sweep: SweepFile,
    /// Where it was read from.
    pub file: PathBuf,
    /// The folder the file's relative paths start from (the repository root).
    pub root: PathBuf,
    /// The points in order.
    pub points: Vec<Point>,
}

/// The label of a value in an id: strings bare, numbers as written, arrays
/// joined by `_`.
fn value_label(v: &toml::Value) -> std::result::Result<String, String> {
    Ok(match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::Array(a) => {
            a.iter().map(value_label).collect::<std::result::Result<Vec<_>, _>>()?.join("_")
        }
        other => return Err(format!("{other} is not a number, string, boolean or array of them")),
    })
}

/// Keeps an id usable as a file name on every system.
fn file_safe(label: &str) -> String {
    label
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || "._+-".contains(c) { c } else { '_' })
        .collect()
}

fn pair_id(key: &str, v: &toml::Value) -> std::result::Result<(String, String), String> {
    let label = file_safe(&value_label(v)?);
    Ok((format!("{key}={label}"), label))
}

fn override_arg(key: &str, v: &toml::Value) -> String {
    format!("{key}={v}")
}

/// Whether expanding a plan checks that the points' data folder exists.
#[derive(Debug, Clone, Copy)]
enum DataFolder {
    Required,
    NotNeeded,
}

impl Plan {
    /// Reads and expands `file`; relative paths in it start from `root`.
    /// Every point's configuration is validated, its data folder included.
    pub fn load(file: &Path, root: &Path) -> Result<Plan> {
        Plan::expand(SweepFile::read(file)?, file, root)
    }

    /// [`Plan::load`] for commands that only read finished results (`plan`,
    /// `report`): the points' settings are validated, but an Omniglot
    /// sweep's data folder need not be there.
    pub fn load_for_reading(file: &Path, root: &Path) -> Result<Plan> {
        Plan::expand_checking(SweepFile::read(file)?, file, root, DataFolder::NotNeeded)
    }

    /// Expands a parsed sweep file and validates every point's configuration.
    pub fn expand(sweep: SweepFile, file: &Path, root: &Path) -> Result<Plan> {
        Plan::expand_checking(sweep, file, root, DataFolder::Required)
    }

    /// [`Plan::expand`], checking the data folder or not.
    fn expand_checking(
        sweep: SweepFile,
        file: &Path,
        root: &Path,
        data: DataFolder,
    ) -> Result<Plan> {
        let origin = file.display().to_string();
        let bad = |reason: String| Error::Sweep { file: origin.clone(), reason };
        let base = match &sweep.base {
            Some(p) => TrainConfig::read(&root.join(p)).map_err(|e| bad(format!("base: {e}")))?,
            None => TrainConfig::default(),
        };
        // Each override alone first, so that an unknown key or a value of the
        // wrong type is named with where it is written; whether the values fit
        // together is judged per point below.
        let single = |key: &str, v: &toml::Value, place: &str| {
            base.with_overrides_unvalidated(&[override_arg(key, v)])
                .map(|_| ())
                .map_err(|e| bad(format!("{place} {key} = {v}: {e}")))
        };
        for (k, v) in &sweep.set {
            single(k, v, "[set]")?;
        }
        let linked = |axis: &str| -> &[String] {
            sweep.links.iter().find(|(a, _)| a == axis).map_or(&[], |(_, keys)| keys.as_slice())
        };
        for (k, values) in &sweep.grid {
            for v in values {
                value_label(v).map_err(|e| bad(format!("[grid] {k}: {e}")))?;
                single(k, v, "[grid]")?;
                for key in linked(k) {
                    single(key, v, &format!("[links] {k} ->"))?;
                }
            }
        }
        for (i, p) in sweep.points.iter().enumerate() {
            for (k, v) in &p.set {
                single(k, v, &format!("[[point]] {}:", i + 1))?;
            }
        }

        // The grid's combinations, first axis outermost.
        let mut combos: Vec<Vec<(String, toml::Value)>> = vec![Vec::new()];
        for (key, values) in &sweep.grid {
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    values.iter().map(move |v| [c.clone(), vec![(key.clone(), v.clone())]].concat())
                })
                .collect();
        }
        let listed: Vec<(String, Overrides)> = sweep
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let id = match &p.id {
                    Some(id) if !id.is_empty() && file_safe(id) == *id && !id.starts_with('.') => {
                        id.clone()
                    }
                    Some(id) => {
                        return Err(bad(format!(
                            "[[point]] {}: id {id:?} must be letters, digits, '.', '_', '+' or '-'",
                            i + 1
                        )))
                    }
                    None if p.set.is_empty() => "base".to_string(),
                    None => p
                        .set
                        .iter()
                        .map(|(k, v)| pair_id(k, v).map(|(id, _)| id))
                        .collect::<std::result::Result<Vec<_>, _>>()
                        .map_err(bad)?
                        .join(","),
                };
                Ok((id, p.set.clone()))
            })
            .collect::<Result<_>>()?;
        // (listed point, grid combination) per point; a listed point in extend mode has no grid coordinates.
        let mut shapes: Vec<(Option<&(String, Overrides)>, &[(String, toml::Value)])> = Vec::new();
        let grid: Vec<&[(String, toml::Value)]> = if sweep.grid.is_empty() {
            Vec::new()
        } else {
            combos.iter().map(Vec::as_slice).collect()
        };
        match sweep.points_mode {
            PointsMode::Extend => {
                shapes.extend(grid.iter().map(|c| (None, *c)));
                shapes.extend(listed.iter().map(|l| (Some(l), &[][..])));
            }
            PointsMode::Cross if listed.is_empty() => {
                shapes.extend(grid.iter().map(|c| (None, *c)))
            }
            PointsMode::Cross if grid.is_empty() => {
                shapes.extend(listed.iter().map(|l| (Some(l), &[][..])))
            }
            PointsMode::Cross => {
                for l in &listed {
                    shapes.extend(grid.iter().map(|c| (Some(l), *c)));
                }
            }
        }

        let mut points = Vec::with_capacity(shapes.len());
        let mut seen: HashMap<String, usize> = HashMap::new();
        for (index, (variant, combo)) in shapes.into_iter().enumerate() {
            let mut parts = Vec::new();
            let mut coords = Vec::new();
            let mut overrides: Overrides = sweep.set.clone();
            if let Some((id, set)) = variant {
                parts.push(id.clone());
                coords.push((POINT_AXIS.to_string(), id.clone()));
                overrides.extend(set.iter().cloned());
            }
            for (k, v) in combo {
                let (part, label) = pair_id(k, v).map_err(bad)?;
                parts.push(part);
                coords.push((k.clone(), label));
                overrides.push((k.clone(), v.clone()));
                overrides.extend(linked(k).iter().map(|key| (key.clone(), v.clone())));
            }
            let id = parts.join(",");
            if let Some(other) = seen.insert(id.clone(), index) {
                return Err(bad(format!("points {other} and {index} have the same id {id}: give the [[point]] entries distinct ids or the axes distinct values")));
            }
            let args: Vec<String> = overrides.iter().map(|(k, v)| override_arg(k, v)).collect();
            let config = base
                .with_overrides_unvalidated(&args)
                .and_then(|c| {
                    match data {
                        DataFolder::Required => c.validate(),
                        DataFolder::NotNeeded => c.validate_settings(),
                    }
                    .map(|()| c)
                })
                .map_err(|e| bad(format!("point {index} ({id}): {e}")))?;
            if config.kind != ModelKind::Icrl {
                return Err(bad(format!("point {index} ({id}): kind = maml; a sweep evaluates ICRL policies (MAML: icrl-run maml)")));
            }
            points.push(Point { index, id, coords, overrides, config });
        }
        Ok(Plan { sweep, file: file.to_path_buf(), root: root.to_path_buf(), points })
    }

    /// Refuses a sweep larger than its `max_points` unless the user said yes.
    pub fn check_size(&self, yes: bool) -> Result<()> {
        if self.points.len() > self.sweep.max_points && !yes {
            return Err(Error::Sweep {
                file: self.file.display().to_string(),
                reason: format!(
                    "{} points is more than max_points = {}: pass --yes to run them all",
                    self.points.len(),
                    self.sweep.max_points
                ),
            });
        }
        Ok(())
    }

    /// The point numbered `index`.
    pub fn point(&self, index: usize) -> Result<&Point> {
        self.points.get(index).ok_or_else(|| Error::Sweep {
            file: self.file.display().to_string(),
            reason: format!(
                "there is no point {index}: the sweep has points 0..{}",
                self.points.len().saturating_sub(1)
            ),
        })
    }

    /// `<results_dir>/<name>`: summaries, tables and figures.
    pub fn results_dir(&self) -> PathBuf {
        self.root.join(&self.sweep.results_dir).join(&self.sweep.name)
    }

    /// The committed summary of a point.
    pub fn summary_path(&self, p: &Point) -> PathBuf {
        self.results_dir().join("points").join(format!("{}.json", p.id))
    }

    /// `<runs_dir>/<name>/<id>`: the point's training run (checkpoints; ignored by git).
    pub fn run_dir(&self, p: &Point) -> PathBuf {
        self.root.join(&self.sweep.runs_dir).join(&self.sweep.name).join(&p.id)
    }

    /// The axes a report plots against: the grid's (and `point` for listed
    /// points), without the seed axis, in order.
    pub fn plot_axes(&self) -> Vec<String> {
        let mut axes = Vec::new();
        if !self.sweep.points.is_empty() {
            axes.push(POINT_AXIS.to_string());
        }
        axes.extend(self.sweep.grid.iter().map(|(k, _)| k.clone()).filter(|k| k != SEED_AXIS));
        axes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::SweepFile;

    fn plan(text: &str) -> Result<Plan> {
        Plan::expand(SweepFile::parse(text, "t.toml")?, Path::new("t.toml"), Path::new("."))
    }

    #[test]
    fn reading_results_needs_no_data_folder() {
        let sweep = |extra: &str| {
            format!("name = \"t\"\n[set]\n\"data.corpus.source\" = \"omniglot\"\n\"data.corpus.omniglot_dir\" = \"/nonexistent/omniglot\"\n{extra}[grid]\nseed = [0]\n")
        };
        let text = sweep("");
        let text = text.as_str();
        let err = plan(text).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/omniglot"), "{err}");
        let p = Plan::expand_checking(
            SweepFile::parse(text, "t.toml").unwrap(),
            Path::new("t.toml"),
            Path::new("."),
            DataFolder::NotNeeded,
        )
        .unwrap();
        assert_eq!(p.points.len(), 1);
        // Settings are still judged.
        let bad = sweep("\"model.n_embd\" = 65\n");
        let err = Plan::expand_checking(
            SweepFile::parse(&bad, "t.toml").unwrap(),
            Path::new("t.toml"),
            Path::new("."),
            DataFolder::NotNeeded,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("not divisible"), "{err}");
    }

    #[test]
    fn the_grid_expands_in_product_order_with_stable_ids() {
        let p = plan("name = \"t\"\n[set]\nsteps = 10\n[grid]\n\"data.n\" = [16, \"all\"]\nseed = [0, 1, 2]\n").unwrap();
        let ids: Vec<&str> = p.points.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "data.n=16,seed=0",
                "data.n=16,seed=1",
                "data.n=16,seed=2",
                "data.n=all,seed=0",
                "data.n=all,seed=1",
                "data.n=all,seed=2"
            ]
        );
        assert!(p.points.iter().enumerate().all(|(i, q)| q.index == i));
        assert_eq!(p.points[4].config.seed, 1);
        assert_eq!(p.points[4].config.data.n, icrl_env::PoolSize::All);
        assert_eq!(p.points[0].config.data.n, icrl_env::PoolSize::Finite(16));
        assert!(p.points.iter().all(|q| q.config.steps == 10));
        assert_eq!(
            p.points[1].coords,
            [("data.n".to_string(), "16".to_string()), ("seed".to_string(), "1".to_string())]
        );
        assert_eq!(p.plot_axes(), ["data.n"]);
        // The same file gives the same plan.
        let again = plan("name = \"t\"\n[set]\nsteps = 10\n[grid]\n\"data.n\" = [16, \"all\"]\nseed = [0, 1, 2]\n").unwrap();
        assert_eq!(again.points, p.points);
        assert_eq!(p.point(5).unwrap().id, "data.n=all,seed=2");
        assert!(p.point(6).unwrap_err().to_string().contains("0..5"));
    }

    #[test]
    fn a_linked_key_takes_its_axis_value_and_stays_out_of_the_id() {
        let p = plan("name = \"t\"\n[set]\nsteps = 10\n[grid]\n\"data.n\" = [16]\nseed = [0, 2]\n[links]\nseed = [\"data.pool_seed\"]\n").unwrap();
        let ids: Vec<&str> = p.points.iter().map(|q| q.id.as_str()).collect();
        assert_eq!(ids, ["data.n=16,seed=0", "data.n=16,seed=2"]);
        for (q, seed) in p.points.iter().zip([0u64, 2]) {
            assert_eq!((q.config.seed, q.config.data.pool_seed), (seed, seed), "{}", q.id);
        }
        let unlinked = plan("name = \"t\"\n[set]\nsteps = 10\n[grid]\nseed = [2]\n").unwrap();
        assert_eq!(unlinked.points[0].config.data.pool_seed, 0, "without the link the pool stays");
        for (links, needle) in [
            ("[links]\n\"data.n\" = [\"data.pool_seed\"]\n", "not a [grid] axis"),
            ("[links]\nseed = [\"seed\"]\n", "a [grid] axis itself"),
            ("[links]\nseed = [\"data.pool_sed\"]\n", "data.pool_sed"),
            ("[links]\nseed = [\"threads\"]\n", "cannot follow an axis"),
        ] {
            let e = plan(&format!("name = \"t\"\n[grid]\nseed = [0]\n{links}"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{links}: {e}");
        }
    }

    #[test]
    fn listed_points_extend_or_cross_the_grid() {
        let text = "name = \"a\"\n[grid]\nseed = [0, 1]\n[[point]]\n[[point]]\nid = \"no-rotation\"\nset = { \"data.env.augment.rotation_deg\" = 0.0 }\n[[point]]\nset = { \"model.n_layer\" = 1 }\n";
        let p = plan(text).unwrap();
        let ids: Vec<&str> = p.points.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(ids, ["seed=0", "seed=1", "base", "no-rotation", "model.n_layer=1"]);
        assert_eq!(p.points[3].config.data.env.augment.rotation_deg, 0.0);
        assert_eq!(p.points[4].config.model.n_layer, 1);
        let crossed = plan(&text.replace("[grid]", "points_mode = \"cross\"\n[grid]")).unwrap();
        let ids: Vec<&str> = crossed.points.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "base,seed=0",
                "base,seed=1",
                "no-rotation,seed=0",
                "no-rotation,seed=1",
                "model.n_layer=1,seed=0",
                "model.n_layer=1,seed=1"
            ]
        );
        assert_eq!(crossed.points[3].config.seed, 1);
        assert_eq!(crossed.points[3].config.data.env.augment.rotation_deg, 0.0);
        assert_eq!(crossed.plot_axes(), ["point"]);
        // Without a grid, the list alone.
        let only = plan("name = \"a\"\n[[point]]\nid = \"x\"\nset = { steps = 5 }\n").unwrap();
        assert_eq!(only.points.len(), 1);
        assert_eq!(only.points[0].config.steps, 5);
    }

    #[test]
    fn bad_overrides_are_named_before_anything_runs() {
        let err = |text: &str| plan(text).unwrap_err().to_string();
        let e = err("name = \"t\"\n[grid]\n\"model.n_layr\" = [1, 2]\n");
        assert!(e.contains("model.n_layr") && e.contains("unknown field"), "{e}");
        let e = err("name = \"t\"\n[grid]\n\"data.n\" = [16, true]\n");
        assert!(e.contains("data.n = true"), "{e}");
        let e = err("name = \"t\"\n[set]\n\"model.n_embd\" = 65\n[grid]\nseed = [0]\n");
        assert!(e.contains("point 0 (seed=0)") && e.contains("divisible"), "{e}");
        let e = err("name = \"t\"\n[set]\n\"model.n_embd\" = \"wide\"\n[grid]\nseed = [0]\n");
        assert!(e.contains("[set] model.n_embd") && e.contains("invalid type"), "{e}");
        // Values valid only together pass.
        plan("name = \"t\"\n[[point]]\nset = { \"optim.lr\" = 1e6, \"optim.min_lr\" = 1e6 }\n")
            .unwrap();
        // Each value is fine alone, the combination is not.
        let e =
            err("name = \"t\"\n[grid]\n\"model.n_embd\" = [64, 48]\n\"model.n_head\" = [4, 32]\n");
        assert!(
            e.contains("point 3 (model.n_embd=48,model.n_head=32)") && e.contains("divisible"),
            "{e}"
        );
        let e = err("name = \"t\"\n[[point]]\nid = \"a\"\n[[point]]\nid = \"a\"\n");
        assert!(e.contains("same id a"), "{e}");
        let e = err("name = \"t\"\n[grid]\nseed = [1, 1]\n");
        assert!(e.contains("same id seed=1"), "{e}");
        let e = err("name = \"t\"\n[[point]]\nid = \"a/b\"\n");
        assert!(e.contains("id \"a/b\""), "{e}");
        let e = err("name = \"t\"\n[grid]\nkind = [\"maml\"]\n");
        assert!(e.contains("kind = maml"), "{e}");
        let e = err("name = \"t\"\nbase = \"no/such.toml\"\n[grid]\nseed = [0]\n");
        assert!(e.contains("no/such.toml"), "{e}");
        let big = plan("name = \"t\"\nmax_points = 2\n[grid]\nseed = [0, 1, 2]\n").unwrap();
        assert!(big.check_size(false).unwrap_err().to_string().contains("--yes"));
        big.check_size(true).unwrap();
    }
}
