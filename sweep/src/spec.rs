//! The sweep file (TOML, committed under `sweeps/`): a base preset, overrides
//! for every point, a grid of axes and/or an explicit list of points, and the
//! final evaluation each point gets.
//!
//! ```toml
//! name = "transition-synthetic"
//! base = "trainer/configs/tiny.toml"       # any preset; relative to the root
//! [set]                                    # overrides applied to every point
//! "eval.every" = 500
//! [grid]                                   # the cartesian product, first axis outermost
//! "data.n" = [16, 64, 256, 1024, 4096, "all"]
//! "seed" = [0, 1, 2]
//! [links]                                  # an axis's value also set on other keys
//! seed = ["data.pool_seed"]                # (ids keep the axis alone)
//! [[point]]                                # irregular points (after the grid, or crossed with it)
//! id = "no-rotation"
//! set = { "data.env.augment.rotation_deg" = 0.0 }
//! [eval]                                   # the final evaluation, by the runtime (tract)
//! tasks = 200
//! seed = 7
//! splits = ["test", "train"]
//! pairings = ["same"]
//! closeness = true
//! # blank_goal = "all"                    # score the model without goal images
//! # oracles = true                        # also the drawing-order oracles
//! # [eval.augment]                        # held-out tasks under the standard augmentations
//! ```

use std::path::{Path, PathBuf};

use icrl_env::{AugmentConfig, Pairing, Split};
use icrl_runtime::EvalMeasures;
use serde::de::{MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};

use crate::error::{Error, Result};

/// `key = value` config overrides in the order the file writes them.
pub type Overrides = Vec<(String, toml::Value)>;

/// One axis of the grid: a config key and the values it takes.
pub type Axis = (String, Vec<toml::Value>);

/// How `[[point]]` entries combine with `[grid]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PointsMode {
    /// The grid's points, then the listed points (default). Without a grid, the
    /// listed points alone.
    #[default]
    Extend,
    /// Every listed point crossed with every grid point (an ablation with seeds).
    Cross,
}

/// One entry of the `[[point]]` list.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointSpec {
    /// Its name in ids and tables; default: built from its overrides (`base` when it has none).
    pub id: Option<String>,
    /// Its overrides, on top of `[set]`.
    #[serde(default, deserialize_with = "ordered_overrides")]
    pub set: Overrides,
}

/// The final evaluation of every point, by the runtime on the point's last ONNX file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, try_from = "RawEvalPlan")]
pub struct EvalPlan {
    /// Tasks per split and pairing. Default 200.
    pub tasks: usize,
    /// Seed of the evaluation tasks. Default 7.
    pub seed: u64,
    /// Splits evaluated. Default `["test", "train"]`.
    pub splits: Vec<Split>,
    /// Pairings evaluated. Default `["same"]`.
    pub pairings: Vec<Pairing>,
    /// Also measure how close the model's one-shot actions are to F-PS's (finite
    /// pools) and copy's. Default true.
    pub closeness: bool,
    /// Draw the held-out tasks with these augmentations instead of each
    /// point's trained ones, so that an augmentation ablation is scored on the
    /// same standard tasks at every point (`[eval.augment]` with no keys: the
    /// standard augmentations; a key changes one of them). The training split
    /// keeps the trained ones. Default none.
    pub augment: Option<AugmentConfig>,
    /// What each evaluation measures beyond the table, in the same keys as
    /// `icrl-run eval`'s flags (`attempts = 4`, `attempt_noise = 0.1`,
    /// `blank_goal = "trial"`, `demo_noise = [0.1, 0.2]`, ...; the rewards
    /// ablation is `attempts_reward_ablation`). The attempts curve and the
    /// suboptimal demonstrations are measured once per split, on the first
    /// pairing; `blank_goal` scores the model blanked (the references are
    /// unchanged: none reads the image) and excludes `closeness`.
    #[serde(flatten)]
    pub measures: EvalMeasures,
}

impl Default for EvalPlan {
    fn default() -> Self {
        Self {
            tasks: 200,
            seed: 7,
            splits: vec![Split::Test, Split::Train],
            pairings: vec![Pairing::Same],
            closeness: true,
            augment: None,
            measures: EvalMeasures::default(),
        }
    }
}

/// `[eval]` as written: [`EvalPlan`]'s keys, and whatever else the table
/// holds, so that an unknown key is refused by name (`deny_unknown_fields`
/// does not work beside `flatten`).
#[derive(Deserialize)]
#[serde(default)]
struct RawEvalPlan {
    tasks: usize,
    seed: u64,
    splits: Vec<Split>,
    pairings: Vec<Pairing>,
    closeness: bool,
    augment: Option<AugmentConfig>,
    #[serde(flatten)]
    measures: EvalMeasures,
    #[serde(flatten)]
    unknown: std::collections::BTreeMap<String, toml::Value>,
}

impl Default for RawEvalPlan {
    fn default() -> Self {
        let p = EvalPlan::default();
        RawEvalPlan {
            tasks: p.tasks,
            seed: p.seed,
            splits: p.splits,
            pairings: p.pairings,
            closeness: p.closeness,
            augment: p.augment,
            measures: p.measures,
            unknown: Default::default(),
        }
    }
}

impl TryFrom<RawEvalPlan> for EvalPlan {
    type Error = String;

    fn try_from(r: RawEvalPlan) -> std::result::Result<EvalPlan, String> {
        if let Some(key) = r.unknown.keys().next() {
            let mut known = vec!["tasks", "seed", "splits", "pairings", "closeness", "augment"];
            known.extend(EvalMeasures::KEYS);
            return Err(format!("unknown field `{key}` in [eval], expected one of {known:?}"));
        }
        Ok(EvalPlan {
            tasks: r.tasks,
            seed: r.seed,
            splits: r.splits,
            pairings: r.pairings,
            closeness: r.closeness,
            augment: r.augment,
            measures: r.measures,
        })
    }
}

/// A sweep file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// The sweep's name: its results go to `<results_dir>/<name>/`.
    pub name: String,
    /// The preset every point starts from (relative to the root); default: the
    /// built-in tiny preset (`TrainConfig::default()`).
    pub base: Option<PathBuf>,
    /// Overrides applied to every point.
    #[serde(default, deserialize_with = "ordered_overrides")]
    pub set: Overrides,
    /// Axes whose cartesian product is the grid, first axis outermost.
    #[serde(default, deserialize_with = "ordered_axes")]
    pub grid: Vec<Axis>,
    /// Keys that take a grid axis's value with it: `seed = ["data.pool_seed"]`
    /// moves the task pool with the trainer's seed. Ids name the axis alone.
    #[serde(default, deserialize_with = "ordered_links")]
    pub links: Vec<(String, Vec<String>)>,
    /// Irregular points.
    #[serde(default, rename = "point")]
    pub points: Vec<PointSpec>,
    /// How `[[point]]` combines with `[grid]`. Default `extend`.
    #[serde(default)]
    pub points_mode: PointsMode,
    /// The final evaluation.
    #[serde(default)]
    pub eval: EvalPlan,
    /// A larger sweep needs `--yes`. Default 64.
    #[serde(default = "default_max_points")]
    pub max_points: usize,
    /// Where summaries, tables and figures go (relative to the root). Default `docs/results`.
    #[serde(default = "default_results_dir")]
    pub results_dir: PathBuf,
    /// Where the points' training runs go (relative to the root). Default `runs/sweeps`.
    #[serde(default = "default_runs_dir")]
    pub runs_dir: PathBuf,
}

fn default_max_points() -> usize {
    64
}
fn default_results_dir() -> PathBuf {
    PathBuf::from("docs/results")
}
fn default_runs_dir() -> PathBuf {
    PathBuf::from("runs/sweeps")
}

impl SweepFile {
    /// Parses and checks a sweep file's text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<SweepFile> {
        let bad = |reason: String| Error::Sweep { file: origin.to_string(), reason };
        let sweep: SweepFile = toml::from_str(text).map_err(|e| {
            bad(icrl_env::shared::io::bounded_message(e.to_string().trim_end(), 2000))
        })?;
        if sweep.name.is_empty()
            || !sweep.name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
            || sweep.name.starts_with('.')
        {
            return Err(bad(format!(
                "name {:?} must be letters, digits, '-', '_' or '.' (it names the results folder)",
                sweep.name
            )));
        }
        for (key, values) in &sweep.grid {
            if values.is_empty() {
                return Err(bad(format!("grid axis {key} is empty")));
            }
            if key == "threads" || key == "name" {
                return Err(bad(format!(
                    "{key} cannot be an axis: it does not change what a point computes"
                )));
            }
        }
        for (axis, keys) in &sweep.links {
            if !sweep.grid.iter().any(|(k, _)| k == axis) {
                return Err(bad(format!("links.{axis}: {axis} is not a [grid] axis")));
            }
            for key in keys {
                if key == axis || sweep.grid.iter().any(|(k, _)| k == key) {
                    return Err(bad(format!(
                        "links.{axis}: {key} is a [grid] axis itself; a linked key follows one axis"
                    )));
                }
                if key == "threads" || key == "name" {
                    return Err(bad(format!(
                        "links.{axis}: {key} cannot follow an axis: it does not change what a point computes"
                    )));
                }
            }
        }
        if sweep.grid.is_empty() && sweep.points.is_empty() {
            return Err(bad("the sweep has no points: give a [grid] or [[point]] entries".into()));
        }
        let e = &sweep.eval;
        if e.tasks == 0 || e.splits.is_empty() || e.pairings.is_empty() {
            return Err(bad(
                "eval.tasks must be positive and eval.splits and eval.pairings non-empty".into(),
            ));
        }
        if let Some(augment) = &e.augment {
            augment.validate().map_err(|err| bad(format!("eval.augment: {err}")))?;
        }
        e.measures.validate().map_err(|err| bad(format!("[eval]: {err}")))?;
        if e.closeness && e.measures.blank_goal.is_some() {
            return Err(bad("eval.closeness is measured with the goal images shown: set it to false with eval.blank_goal".into()));
        }
        Ok(sweep)
    }

    /// Reads a sweep file.
    pub fn read(path: &Path) -> Result<SweepFile> {
        let text =
            icrl_env::shared::io::read_text_bounded(path, icrl_env::shared::io::FileKind::Config)
                .map_err(|e| Error::Sweep {
                file: path.display().to_string(),
                reason: format!("cannot read the sweep file: {e}"),
            })?;
        SweepFile::parse(&text, &path.display().to_string())
    }
}

/// Reads a TOML table as its `(key, value)` pairs in the file's order (a plain
/// map would sort the keys, and the grid's order is the points' order).
struct Ordered<V>(Vec<(String, V)>);

impl<'de, V: Deserialize<'de>> Deserialize<'de> for Ordered<V> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Entries<V>(std::marker::PhantomData<V>);
        impl<'de, V: Deserialize<'de>> Visitor<'de> for Entries<V> {
            type Value = Ordered<V>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a table of config keys")
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<Ordered<V>, A::Error> {
                let mut out: Vec<(String, V)> = Vec::new();
                while let Some((k, v)) = map.next_entry::<String, V>()? {
                    out.push((k, v));
                }
                Ok(Ordered(out))
            }
        }
        d.deserialize_map(Entries(std::marker::PhantomData))
    }
}

fn ordered_overrides<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Overrides, D::Error> {
    Ok(Ordered::<toml::Value>::deserialize(d)?.0)
}

fn ordered_links<'de, D: Deserializer<'de>>(
    d: D,
) -> std::result::Result<Vec<(String, Vec<String>)>, D::Error> {
    Ok(Ordered::<Vec<String>>::deserialize(d)?.0)
}

fn ordered_axes<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Vec<Axis>, D::Error> {
    Ok(Ordered::<Vec<toml::Value>>::deserialize(d)?.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_and_overrides_keep_the_file_order() {
        let s = SweepFile::parse(
            "name = \"x\"\n[set]\n\"z.b\" = 1\n\"a.c\" = 2\n[grid]\n\"seed\" = [0, 1]\n\"data.n\" = [16, \"all\"]\n\"model.n_layer\" = [1]\n",
            "x.toml",
        )
        .unwrap();
        let keys: Vec<&str> = s.grid.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, ["seed", "data.n", "model.n_layer"]);
        let set: Vec<&str> = s.set.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(set, ["z.b", "a.c"]);
        assert_eq!(s.eval, EvalPlan::default());
        assert_eq!(s.max_points, 64);
    }

    #[test]
    fn malformed_files_are_errors_naming_the_file_and_the_problem() {
        let err = |text: &str| SweepFile::parse(text, "bad.toml").unwrap_err().to_string();
        assert!(
            err("name = \"x\"\n[grid]\n\"data.n\" = []\n").contains("grid axis data.n is empty")
        );
        assert!(err("name = \"x\"\n").contains("no points"));
        assert!(err("name = \"a/b\"\n[grid]\nseed = [1]\n").contains("name"));
        assert!(err("name = \"x\"\nbogus = 1\n[grid]\nseed = [1]\n").contains("unknown field"));
        assert!(err("name = \"x\"\n[grid]\nseed = 1\n").contains("bad.toml"));
        assert!(err("name = \"x\"\n[grid]\nseed = [1]\n[eval]\nsplits = [\"valid\"]\n")
            .contains("valid"));
        assert!(err("name = \"x\"\n[grid\n").contains("bad.toml"));
        assert!(
            err("name = \"x\"\n[grid]\nthreads = [1, 2]\n").contains("threads cannot be an axis")
        );
        assert!(err("name = \"x\"\n[grid]\nseed = [1]\n[eval]\nblank_goal = \"all\"\n")
            .contains("closeness"));
        assert!(err(
            "name = \"x\"\n[grid]\nseed = [1]\n[eval]\nblank_goal = \"some\"\ncloseness = false\n"
        )
        .contains("some"));
        // [eval] takes the evaluation's measurements beside its own keys, and
        // refuses an unknown key, or a deviation no evaluation can play, by name.
        assert!(err("name = \"x\"\n[grid]\nseed = [1]\n[eval]\nattempt = 4\n")
            .contains("unknown field `attempt` in [eval]"));
        assert!(err(
            "name = \"x\"\n[grid]\nseed = [1]\n[eval]\nattempts = 2\nattempt_noise = -1.0\n"
        )
        .contains("attempt noise must be finite"));
        assert!(err("name = \"x\"\n[grid]\nseed = [1]\n[eval]\ndemo_noise = [0.1, 2.0]\n")
            .contains("demonstration noise"));
        let ok = SweepFile::parse(
            "name = \"x\"\n[grid]\nseed = [1]\n[eval]\nblank_goal = \"trial\"\ncloseness = false\n",
            "ok.toml",
        )
        .unwrap();
        assert_eq!(ok.eval.measures.blank_goal, Some(icrl_env::GoalBlanking::Trial));
        assert_eq!(ok.eval.augment, None);
        let standard =
            SweepFile::parse("name = \"x\"\n[grid]\nseed = [1]\n[eval.augment]\n", "ok.toml")
                .unwrap();
        assert_eq!(standard.eval.augment, Some(AugmentConfig::default()));
        let no_shear = SweepFile::parse(
            "name = \"x\"\n[grid]\nseed = [1]\n[eval.augment]\nshear = 0.0\n",
            "ok.toml",
        )
        .unwrap();
        assert_eq!(
            no_shear.eval.augment,
            Some(AugmentConfig { shear: 0.0, ..AugmentConfig::default() })
        );
        assert!(err("name = \"x\"\n[grid]\nseed = [1]\n[eval.augment]\nshaer = 0.0\n")
            .contains("shaer"));
        assert!(
            err("name = \"x\"\n[grid]\nseed = [1]\n[eval.augment]\nzoom = 1.5\n").contains("zoom")
        );
    }
}
