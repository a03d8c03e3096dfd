//! The regression gate for exported models (`icrl-run check`, `icrl-run
//! bless`): a model folder in the layout of `models/` (`model.onnx`,
//! `test_data_set_*/`, `eval.json`) passes when its file loads, every
//! backend-test data set replays in tract within [`DATA_SET_TOLERANCE`], and
//! the evaluation recorded in `eval.json` is reproduced within a tolerance
//! that `eval.json` states (or the command line gives), never the figure's own
//! confidence interval.
//!
//! `eval.json` is what `icrl-run eval --json` (ICRL) or `icrl-run maml --json`
//! (MAML: the adaptation curve) prints, plus `format_version`, `tolerance`
//! (on every mean distance) and `curve_tolerance` (on each step of the
//! one-shot curve). Files from before these fields are version 1 and use the
//! defaults below.

use std::path::{Path, PathBuf};

use icrl_env::{Interval, SourceKind};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::eval_measures::EvalMeasures;
use crate::icrl::IcrlPolicy;
use crate::maml::{AdaptConfig, MamlPolicy};
use crate::policy_eval::{evaluate_policy, EvalSpec};
use crate::report::icrl_vs_maml::{adaptation_curve, doubling, Point};
use crate::seal_rule::SealRule;

/// The newest `eval.json` version this runtime reads and writes.
pub const EVAL_FORMAT_VERSION: u32 = 1;
/// Max relative error of a backend-test data set replayed in tract (DESIGN section 5).
pub const DATA_SET_TOLERANCE: f64 = 1e-4;
/// Default tolerance on a recorded mean distance (absolute), from the
/// variation measured across the runtime's ISA paths: re-evaluating the four
/// shipped models with tract on AVX-512, capped at AVX2+FMA and capped below
/// AVX (`TRACT_CPU_ISA`, docs/HARDENING.md) moved no recorded mean by more
/// than 1.95e-7 (MAML after 16 steps, no-AVX path) and no one-shot mean by
/// more than 3.4e-9. 2e-5 is 100 times the largest shift, and 55 times
/// smaller than the smallest 95% half-width of a shipped model's figure
/// (0.0011, tiny-synthetic's one-shot mean), so a real change fails long
/// before an interval would show it.
pub const DEFAULT_TOLERANCE: f64 = 2e-5;
/// The largest tolerance the gate accepts, from `eval.json` or the command
/// line: below that smallest half-width (0.0011), so that no tolerance lets
/// through a change as large as the figure's own interval.
pub const MAX_TOLERANCE: f64 = 1e-3;
/// Default tolerance on each step of the recorded one-shot curve (absolute):
/// the same measurement moved no per-step mean by more than 2.5e-8.
pub const DEFAULT_CURVE_TOLERANCE: f64 = 2e-5;

/// How the gate checks: tolerances given on the command line (they override
/// `eval.json`'s), and what it accepts that it refuses by default.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CheckOptions {
    /// On every mean distance.
    pub tolerance: Option<f64>,
    /// On each step of the one-shot curve.
    pub curve_tolerance: Option<f64>,
    /// Check a file that carries no integrity seal instead of refusing it
    /// (its [`ModelCheck::sealed`] is then false, and the CLI warns).
    pub allow_unsealed: bool,
}

/// The seal rule of the gate: the seal is required unless `allow_unsealed`
/// (and then still where the environment requires it).
fn gate_rule(allow_unsealed: bool) -> Result<SealRule> {
    if allow_unsealed {
        SealRule::from_env()
    } else {
        Ok(SealRule::Required)
    }
}

/// Loads a model file as either kind of policy under the gate's rule; an
/// unsealed file is refused with the gate's own remedy.
fn load_gated(
    bytes: &[u8],
    name: &str,
    allow_unsealed: bool,
) -> Result<std::result::Result<IcrlPolicy, MamlPolicy>> {
    let rule = gate_rule(allow_unsealed)?;
    let loaded = match IcrlPolicy::from_bytes_with(bytes, name, rule) {
        Ok(p) => Ok(Ok(p)),
        Err(Error::Foreign { .. }) => MamlPolicy::from_bytes_with(bytes, name, rule).map(Err),
        Err(e) => Err(e),
    };
    loaded.map_err(|e| match e {
        Error::Unsealed { path } if !allow_unsealed => Error::BadInput(format!(
            "{path} carries no integrity seal, so damage to it cannot be detected: the gate \
             refuses unsealed files (`icrl-run seal` adds the seal; --allow-unsealed checks it \
             anyway)"
        )),
        e => e,
    })
}

/// One figure compared with its recorded value.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureCheck {
    /// What it is: `test_data_set_0`, `zero_shot`, `one_shot`, `one_shot_step_7`, `after_16_steps`.
    pub figure: String,
    /// Its value now (for a data set: the worst relative error).
    pub now: f64,
    /// The recorded value (for a data set: 0).
    pub recorded: f64,
    /// The largest difference allowed.
    pub tolerance: f64,
    /// Whether it is within the tolerance.
    pub pass: bool,
}

/// A model folder's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// Every figure within its tolerance.
    Pass,
    /// Some figure outside its tolerance.
    Regressed,
    /// The folder cannot be checked: no model, a damaged file or data set, an eval.json from a newer format.
    BadInput,
    /// The data sets pass, the figures could not be re-run here (an Omniglot model without OMNIGLOT_DIR).
    Skipped,
}

/// The check of one model folder.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelCheck {
    /// The folder.
    pub dir: String,
    /// `icrl-policy` or `maml-policy`, once the file loaded.
    pub kind: Option<String>,
    /// Whether the file carries a valid seal (false: unsealed and allowed,
    /// or not loaded).
    pub sealed: bool,
    /// The verdict.
    pub status: Status,
    /// Why it is bad input or skipped.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    /// Every figure compared.
    pub figures: Vec<FigureCheck>,
}

/// A MAML model's `eval.json`: the adaptation curve (as `icrl-run maml --json` prints it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MamlRecord {
    /// The file evaluated.
    pub model: String,
    /// The data source.
    pub source: SourceKind,
    /// The tasks.
    pub spec: EvalSpec,
    /// Demonstrated episodes per task.
    pub episodes: usize,
    /// How it adapted.
    pub adapt: AdaptConfig,
    /// The inner learning rate in the file.
    pub meta_inner_lr: f32,
    /// Trial distance after 0, 1, 2, 4, .. gradient steps.
    pub by_steps: Vec<Point>,
}

/// An ICRL model's recorded row: what `check` compares.
#[derive(Debug, Clone, Deserialize)]
struct IcrlRow {
    zero_shot: Option<Interval>,
    one_shot: Option<Interval>,
    #[serde(default)]
    one_shot_by_step: Vec<f64>,
}

/// The fields `check` reads from an ICRL `eval.json`.
#[derive(Debug, Clone, Deserialize)]
struct IcrlRecord {
    split: icrl_env::Split,
    tasks: usize,
    source: SourceKind,
    n: String,
    pairing: icrl_env::Pairing,
    seed: u64,
    rows: Vec<IcrlRow>,
    /// `icrl-run eval --attempts N`: the model's curve is the first.
    #[serde(default)]
    attempts: Vec<RecordedCurve>,
}

/// A recorded attempts curve: the distance of each attempt.
#[derive(Debug, Clone, Deserialize)]
struct RecordedCurve {
    distance: Vec<Interval>,
}

/// What [`icrl_plan`] reads from an ICRL record.
struct IcrlPlan {
    spec: EvalSpec,
    zero: Interval,
    one: Interval,
    by_step: Vec<f64>,
    /// The model's recorded distance per attempt (empty: none recorded).
    attempts: Vec<f64>,
}

/// The gate's own fields of an `eval.json`.
#[derive(Debug, Clone, Default, Deserialize)]
struct Gate {
    format_version: Option<u64>,
    tolerance: Option<f64>,
    curve_tolerance: Option<f64>,
}

/// Checks a tolerance: finite, non-negative and at most [`MAX_TOLERANCE`].
pub fn validate_tolerance(what: &str, value: f64) -> Result<f64> {
    if value.is_finite() && (0.0..=MAX_TOLERANCE).contains(&value) {
        Ok(value)
    } else {
        Err(Error::BadInput(format!(
            "{what} is {value}: a tolerance must be finite, >= 0 and at most {MAX_TOLERANCE:e} \
             (below the smallest 95% half-width of a shipped model's figure)"
        )))
    }
}

/// The top-level keys an `eval.json` may hold: the gate's own, those of an
/// `icrl-run eval --json` report and those of an `icrl-run maml --json`
/// record. Any other is refused, so that a misspelled gate key
/// (`tolerance_typo`) is an error instead of being ignored.
const RECORD_KEYS: [&str; 23] = [
    "format_version",
    "tolerance",
    "curve_tolerance",
    "split",
    "tasks",
    "source",
    "n",
    "pairing",
    "seed",
    "augment",
    "rows",
    "closeness",
    "attempts",
    "attempts_explored",
    "attempts_rewards_replaced",
    "suboptimal_demos",
    "order_free",
    "model",
    "spec",
    "episodes",
    "adapt",
    "meta_inner_lr",
    "by_steps",
];

impl Gate {
    /// The gate's fields of `recorded`; a field of the wrong type is an
    /// error, never a silent fall-back to the defaults, and an unknown key
    /// is an error too.
    fn read(recorded: &serde_json::Value, path: &Path) -> Result<Gate> {
        if let Some(obj) = recorded.as_object() {
            let unknown: Vec<&str> =
                obj.keys().map(String::as_str).filter(|k| !RECORD_KEYS.contains(k)).collect();
            if !unknown.is_empty() {
                return Err(malformed(
                    path,
                    format!(
                        "unknown key(s) {}: the gate reads format_version, tolerance and curve_tolerance beside an evaluation record",
                        unknown.join(", ")
                    ),
                ));
            }
        }
        let gate: Gate = serde_json::from_value(recorded.clone()).map_err(|e| {
            malformed(path, format!("format_version, tolerance or curve_tolerance: {e}"))
        })?;
        for (what, v) in [("tolerance", gate.tolerance), ("curve_tolerance", gate.curve_tolerance)]
        {
            if let Some(v) = v {
                validate_tolerance(&format!("{}: {what}", path.display()), v)?;
            }
        }
        Ok(gate)
    }
}

fn io(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Io { path: path.display().to_string(), reason: e.to_string() }
}

/// The backend-test data sets of a model folder, in order (`test_data_set_0`, `_1`, ...).
pub fn data_sets(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut sets: Vec<(usize, PathBuf)> = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| io(dir, e))? {
        let path = entry.map_err(|e| io(dir, e))?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if let Some(i) = name.strip_prefix("test_data_set_").and_then(|i| i.parse::<usize>().ok()) {
            // A data set that is not a folder (a plain file, a broken or
            // looping link) is an error, not a set silently left unchecked.
            if !path.is_dir() {
                return Err(Error::BadInput(format!(
                    "{} is not a folder of input_*.pb / output_*.pb (a file, or a link that does not resolve)",
                    path.display()
                )));
            }
            sets.push((i, path));
        }
    }
    sets.sort();
    Ok(sets.into_iter().map(|(_, p)| p).collect())
}

/// A check that stopped on bad input; `sealed` as far as the file was read
/// (false before it loaded), so that a sealed model is never reported unsealed.
fn bad(
    dir: &Path,
    kind: Option<String>,
    sealed: bool,
    figures: Vec<FigureCheck>,
    e: impl std::fmt::Display,
) -> ModelCheck {
    ModelCheck {
        dir: dir.display().to_string(),
        kind,
        sealed,
        status: Status::BadInput,
        message: Some(e.to_string()),
        figures,
    }
}

fn compare(figure: impl Into<String>, now: f64, recorded: f64, tolerance: f64) -> FigureCheck {
    FigureCheck {
        figure: figure.into(),
        now,
        recorded,
        tolerance,
        pass: (now - recorded).abs() <= tolerance,
    }
}

/// An `eval.json` as the gate reads it before it re-runs anything.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The whole record.
    pub value: serde_json::Value,
    /// The tolerance on every mean distance (the command line's, else the
    /// record's, else [`DEFAULT_TOLERANCE`]).
    pub tolerance: f64,
    /// The tolerance on each step of the one-shot curve.
    pub curve_tolerance: f64,
}

/// Reads `text`, the contents of `path` (an `eval.json`), as the gate does
/// before it re-runs anything: valid JSON, the gate's fields and their
/// tolerances (and `opts`' overrides), a format version this runtime reads,
/// and a record of the model's kind (`icrl`: `icrl-run eval --json`, else
/// `icrl-run maml --json`). Every problem is a [`Error::BadInput`] naming
/// the file.
pub fn read_recorded(text: &str, path: &Path, icrl: bool, opts: &CheckOptions) -> Result<Recorded> {
    let value: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| Error::BadInput(format!("{} is not valid JSON: {e}", path.display())))?;
    let gate = Gate::read(&value, path)?;
    for (what, v) in [("--tolerance", opts.tolerance), ("--curve-tolerance", opts.curve_tolerance)]
    {
        if let Some(v) = v {
            validate_tolerance(what, v)?;
        }
    }
    let version = gate.format_version.unwrap_or(1);
    if version == 0 || version > EVAL_FORMAT_VERSION as u64 {
        return Err(malformed(
            path,
            format!(
                "format_version {version} is newer than this runtime reads ({EVAL_FORMAT_VERSION})"
            ),
        ));
    }
    if icrl {
        icrl_plan(&value, path)?;
    } else {
        read_maml_record(&value, path)?;
    }
    Ok(Recorded {
        tolerance: opts.tolerance.or(gate.tolerance).unwrap_or(DEFAULT_TOLERANCE),
        curve_tolerance: opts
            .curve_tolerance
            .or(gate.curve_tolerance)
            .unwrap_or(DEFAULT_CURVE_TOLERANCE),
        value,
    })
}

/// The evaluation an ICRL record asks for, and the model's recorded row.
fn icrl_plan(recorded: &serde_json::Value, path: &Path) -> Result<IcrlPlan> {
    let r: IcrlRecord = serde_json::from_value(recorded.clone())
        .map_err(|e| malformed(path, format!("not an `icrl-run eval --json` record ({e})")))?;
    let want = r.rows.into_iter().next().ok_or_else(|| malformed(path, "no rows"))?;
    let (Some(zero), Some(one)) = (want.zero_shot, want.one_shot) else {
        return Err(malformed(path, "the model's row (the first) lacks zero_shot or one_shot"));
    };
    let n = r.n.parse().map_err(|e| malformed(path, e))?;
    let attempts: Vec<f64> = match r.attempts.first() {
        Some(c) if c.distance.is_empty() => {
            return Err(malformed(path, "the model's attempts curve (the first) has no attempt"))
        }
        Some(c) => c.distance.iter().map(|i| i.mean).collect(),
        None => Vec::new(),
    };
    let spec = EvalSpec {
        source: Some(r.source),
        n: Some(n),
        pairing: Some(r.pairing),
        measures: EvalMeasures { attempts: attempts.len(), ..Default::default() },
        ..EvalSpec::new(r.split, r.tasks, r.seed)
    };
    Ok(IcrlPlan { spec, zero, one, by_step: want.one_shot_by_step, attempts })
}

/// A MAML record.
fn read_maml_record(recorded: &serde_json::Value, path: &Path) -> Result<MamlRecord> {
    serde_json::from_value(recorded.clone())
        .map_err(|e| malformed(path, format!("not an `icrl-run maml --json` record ({e})")))
}

/// Checks one model folder.
pub fn check_model(dir: &Path, opts: &CheckOptions) -> ModelCheck {
    let onnx = dir.join("model.onnx");
    if !onnx.is_file() {
        return bad(dir, None, false, Vec::new(), format!("{} holds no model.onnx", dir.display()));
    }
    let bytes =
        match icrl_env::shared::io::read_bounded(&onnx, icrl_env::shared::io::FileKind::Model) {
            Ok(b) => b,
            Err(e) => return bad(dir, None, false, Vec::new(), io(&onnx, e)),
        };
    let name = onnx.display().to_string();
    let policy = match load_gated(&bytes, &name, opts.allow_unsealed) {
        Ok(p) => p,
        Err(e) => return bad(dir, None, false, Vec::new(), e),
    };
    let info = match &policy {
        Ok(p) => p.info(),
        Err(m) => m.info(),
    };
    let (kind, sealed) = (Some(info.kind.clone()), info.digest.is_some());
    let mut figures = Vec::new();
    let sets = match data_sets(dir) {
        Ok(s) if s.is_empty() => {
            return bad(dir, kind, sealed, figures, format!("{} holds no backend-test data set (test_data_set_*/, written beside every exported checkpoint)", dir.display()))
        }
        Ok(s) => s,
        Err(e) => return bad(dir, kind, sealed, figures, e),
    };
    for set in &sets {
        match crate::data_set_replay::replay_data_set(&onnx, set) {
            Ok(err) => figures.push(FigureCheck {
                figure: set
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                now: err,
                recorded: 0.0,
                tolerance: DATA_SET_TOLERANCE,
                pass: err <= DATA_SET_TOLERANCE,
            }),
            Err(e) => return bad(dir, kind, sealed, figures, e),
        }
    }
    let eval_path = dir.join("eval.json");
    let text = match icrl_env::shared::io::read_text_bounded(
        &eval_path,
        icrl_env::shared::io::FileKind::Json,
    ) {
        Ok(t) => t,
        Err(e) => return bad(dir, kind, sealed, figures, io(&eval_path, e)),
    };
    let Recorded { value: recorded, tolerance: tol, curve_tolerance: curve_tol } =
        match read_recorded(&text, &eval_path, policy.is_ok(), opts) {
            Ok(r) => r,
            Err(e) => return bad(dir, kind, sealed, figures, e),
        };
    let source = recorded.get("source").and_then(|s| s.as_str()).unwrap_or("synthetic");
    if source == "omniglot" && std::env::var_os("OMNIGLOT_DIR").is_none() {
        let status =
            if figures.iter().all(|f| f.pass) { Status::Skipped } else { Status::Regressed };
        return ModelCheck {
            dir: dir.display().to_string(),
            kind,
            sealed,
            status,
            message: Some("OMNIGLOT_DIR is unset: the recorded figures were not re-run".into()),
            figures,
        };
    }
    let rerun = match &policy {
        Ok(p) => rerun_icrl(p, &recorded, &eval_path, tol, curve_tol),
        Err(m) => rerun_maml(m, &recorded, &eval_path, tol),
    };
    match rerun {
        Ok(f) => figures.extend(f),
        Err(e) => return bad(dir, kind, sealed, figures, e),
    }
    let status = if figures.iter().all(|f| f.pass) { Status::Pass } else { Status::Regressed };
    ModelCheck { dir: dir.display().to_string(), kind, sealed, status, message: None, figures }
}

fn malformed(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::BadInput(format!("{}: {e}", path.display()))
}

fn rerun_icrl(
    policy: &IcrlPolicy,
    recorded: &serde_json::Value,
    path: &Path,
    tol: f64,
    curve_tol: f64,
) -> Result<Vec<FigureCheck>> {
    let IcrlPlan {
        spec,
        zero: want_zero,
        one: want_one,
        by_step: want_by_step,
        attempts: want_attempts,
    } = icrl_plan(recorded, path)?;
    let now = evaluate_policy(policy, &spec, false)?;
    let got = &now.rows[0];
    let missing = || Error::BadInput("the evaluation produced no figure".into());
    let mut out = vec![
        compare("zero_shot", got.zero_shot.ok_or_else(missing)?.mean, want_zero.mean, tol),
        compare("one_shot", got.one_shot.ok_or_else(missing)?.mean, want_one.mean, tol),
    ];
    if !want_by_step.is_empty() {
        if want_by_step.len() != got.one_shot_by_step.len() {
            return Err(malformed(
                path,
                format!(
                    "one_shot_by_step has {} steps, the model's horizon {}",
                    want_by_step.len(),
                    got.one_shot_by_step.len()
                ),
            ));
        }
        // The curve as one figure: its worst step.
        let diff = |t: usize| (got.one_shot_by_step[t] - want_by_step[t]).abs();
        let step =
            (0..want_by_step.len()).max_by(|&a, &b| diff(a).total_cmp(&diff(b))).unwrap_or(0);
        out.push(compare(
            format!("one_shot_step_{}", step + 1),
            got.one_shot_by_step[step],
            want_by_step[step],
            curve_tol,
        ));
    }
    if !want_attempts.is_empty() {
        let got = now.attempts.first().ok_or_else(missing)?.means();
        for (k, (g, w)) in got.iter().zip(&want_attempts).enumerate() {
            out.push(compare(format!("attempt_{}", k + 1), *g, *w, tol));
        }
    }
    Ok(out)
}

fn rerun_maml(
    policy: &MamlPolicy,
    recorded: &serde_json::Value,
    path: &Path,
    tol: f64,
) -> Result<Vec<FigureCheck>> {
    let r = read_maml_record(recorded, path)?;
    let steps: Vec<usize> = r.by_steps.iter().map(|p| p.x).collect();
    let now = adaptation_curve(policy, &r.spec, r.episodes, &steps, r.adapt)?;
    Ok(now
        .iter()
        .zip(&r.by_steps)
        .map(|(g, w)| {
            compare(format!("after_{}_steps", w.x), g.distance.mean, w.distance.mean, tol)
        })
        .collect())
}

/// What `bless` evaluates.
#[derive(Debug, Clone, PartialEq)]
pub struct BlessSpec {
    /// Training-pool or held-out tasks.
    pub split: icrl_env::Split,
    /// Number of tasks (default: 200 for ICRL, 50 for MAML).
    pub tasks: Option<usize>,
    /// Seed of the tasks.
    pub seed: u64,
    /// The tolerance to record (default [`DEFAULT_TOLERANCE`]).
    pub tolerance: f64,
    /// The per-step tolerance to record (default [`DEFAULT_CURVE_TOLERANCE`]).
    pub curve_tolerance: f64,
    /// MAML: gradient steps (the curve reports 0, 1, 2, 4, .. up to this) and demonstrated episodes.
    pub maml_steps: usize,
    /// MAML: demonstrated episodes per task.
    pub maml_episodes: usize,
    /// Also record a new backend-test data set (the next free
    /// `test_data_set_N`): the inputs of `test_data_set_0` with the outputs
    /// tract computes for them now.
    pub data_set: bool,
    /// Bless a file that carries no integrity seal instead of refusing it.
    pub allow_unsealed: bool,
    /// ICRL: also record the model's curve over this many attempts with no
    /// demonstration (0: none), which the gate then re-plays attempt by attempt.
    pub attempts: usize,
}

impl Default for BlessSpec {
    fn default() -> Self {
        Self {
            split: icrl_env::Split::Test,
            tasks: None,
            seed: 1,
            tolerance: DEFAULT_TOLERANCE,
            curve_tolerance: DEFAULT_CURVE_TOLERANCE,
            maml_steps: 16,
            maml_episodes: 16,
            data_set: false,
            allow_unsealed: false,
            attempts: 0,
        }
    }
}

/// Records `dir/eval.json` from the runtime's own evaluation, atomically
/// (and with `spec.data_set` a new backend-test data set). Returns the files written.
pub fn bless(dir: &Path, spec: &BlessSpec) -> Result<Vec<PathBuf>> {
    validate_tolerance("the tolerance", spec.tolerance)?;
    validate_tolerance("the curve tolerance", spec.curve_tolerance)?;
    let onnx = dir.join("model.onnx");
    let bytes = icrl_env::shared::io::read_bounded(&onnx, icrl_env::shared::io::FileKind::Model)
        .map_err(|e| io(&onnx, e))?;
    let name = onnx.display().to_string();
    let mut record = match load_gated(&bytes, &name, spec.allow_unsealed)? {
        Ok(policy) => {
            let eval = EvalSpec {
                measures: EvalMeasures { attempts: spec.attempts, ..Default::default() },
                ..EvalSpec::new(spec.split, spec.tasks.unwrap_or(200), spec.seed)
            };
            serde_json::to_value(evaluate_policy(&policy, &eval, true)?)
                .expect("a report serialises")
        }
        Err(maml) => {
            let eval = EvalSpec::new(spec.split, spec.tasks.unwrap_or(50), spec.seed);
            let adapt = AdaptConfig { steps: spec.maml_steps, ..AdaptConfig::default() };
            serde_json::to_value(maml_record(&maml, &name, &eval, spec.maml_episodes, adapt)?)
                .expect("a record serialises")
        }
    };
    let obj = record.as_object_mut().expect("records are objects");
    obj.insert("format_version".into(), EVAL_FORMAT_VERSION.into());
    obj.insert("tolerance".into(), spec.tolerance.into());
    obj.insert("curve_tolerance".into(), spec.curve_tolerance.into());
    let mut written = Vec::new();
    if spec.data_set {
        let first = dir.join("test_data_set_0");
        if !first.is_dir() {
            return Err(Error::BadInput(format!(
                "--data-set takes its inputs from {}, which does not exist",
                first.display()
            )));
        }
        let next = (1..)
            .map(|i| dir.join(format!("test_data_set_{i}")))
            .find(|p| !p.exists())
            .expect("a free index");
        crate::data_set_replay::record_data_set(&onnx, &first, &next)?;
        written.push(next);
    }
    let path = dir.join("eval.json");
    let text = serde_json::to_string_pretty(&record).expect("serialises") + "\n";
    icrl_env::shared::io::write_atomic(&path, text.as_bytes())?;
    written.push(path);
    Ok(written)
}

/// A MAML policy's adaptation curve as `eval.json` records it.
pub fn maml_record(
    maml: &MamlPolicy,
    model: &str,
    spec: &EvalSpec,
    episodes: usize,
    adapt: AdaptConfig,
) -> Result<MamlRecord> {
    let by_steps = adaptation_curve(maml, spec, episodes, &doubling(adapt.steps), adapt)?;
    let source = spec.source.unwrap_or(crate::policy_eval::trained_on(maml.info()).0.source);
    Ok(MamlRecord {
        model: model.to_string(),
        source,
        spec: spec.clone(),
        episodes,
        adapt,
        meta_inner_lr: maml.meta_inner_lr(),
        by_steps,
    })
}
