//! A seeded mutation fuzzer over everything a user feeds the project: demo
//! files, stroke files, drawings, training configs and `--set` overrides,
//! sweep files, `--dynamics` strings, ONNX model bytes (the shipped ICRL
//! and MAML models sealed, and the ICRL model with its seal stripped, so that
//! tract itself sees damaged graphs), the regression gate's inputs (a model
//! folder's `eval.json` and its backend-test data set), and the command
//! lines of `icrl-run` and `icrl-env`, run as processes. Every refusal is
//! counted by its cause: the seal, tract, or the project's own validation.
//!
//! Each case `i` of a run with seed `s` is a pure function of `(s, i)`: a
//! failure prints both and replays alone. A case passes when the entry point
//! returns (accepting or refusing the input with an error) and fails when it
//! panics, or when a damaged sealed model is accepted.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

use crate::fuzz_case::contained;
pub use crate::fuzz_case::{mutate_bytes, Cause, Outcome};

/// What a case feeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Target {
    /// A demo file, parsed and, when accepted, rolled out by the shipped model.
    Demo,
    /// An Omniglot stroke file, parsed and turned into a drawing.
    Strokes,
    /// A user's drawing (SVG or JSON strokes), parsed, normalised and made into a demo.
    Drawing,
    /// A training config (TOML) and a `--set` override.
    Config,
    /// A sweep file, parsed and expanded into its points.
    Sweep,
    /// The sealed shipped model's bytes: any accepted mutant is damage let through.
    SealedModel,
    /// The shipped model with its seal stripped: tract parses and plans the
    /// damage; a mutant that loads is rolled out once.
    UnsealedModel,
    /// The shipped model's graph edited as a graph (an extra output, a node
    /// of any operator, a huge stored tensor) and re-sealed, as a stranger
    /// could: refused by the graph contract, or within it and rolled out
    /// once ([`crate::graph_mutants`]).
    ResealedGraph,
    /// The sealed shipped MAML model's bytes, through the MAML loader.
    SealedMaml,
    /// A `--dynamics` string (`rotation=30,zoom=1.1,...`).
    Dynamics,
    /// A model folder's `eval.json`, read as the regression gate reads it
    /// before re-running anything ([`icrl_runtime::report::check::read_recorded`]).
    GateRecord,
    /// One file of the shipped model's backend-test data set, replayed in
    /// tract as the gate replays it.
    DataSet,
    /// A mutated command line of `icrl-run` or `icrl-env` (the binaries
    /// beside this one), run as a process in a folder of its own: a panic
    /// (exit 101), a signal or a hang of 60 s fails.
    Cli,
    /// An SVG of `<g>` elements nested up to 200,000 deep (the parser
    /// recursed once per level: a stack overflow aborts the process).
    NestedSvg,
    /// A `metrics.jsonl` cut or damaged as a crash or a full disk leaves it,
    /// then cut back to a checkpoint as a resumed run does: every line left
    /// must be a whole JSON record, none past the checkpoint.
    CutJsonl,
    /// A checkpoint folder with one of its files damaged (bytes edited,
    /// cut, emptied): the digests a resume verifies must refuse it.
    DamagedCheckpoint,
    /// A file that never ends or is too large (`/dev/zero`, a link to it, a
    /// sparse file one byte over the bound, a folder, a link loop) read as
    /// each kind of input: refused at its bound, never read whole.
    UnboundedFile,
    /// Two to four writers racing for one run folder's lock, as two
    /// `icrl-train` processes started together: never two holders at once.
    ConcurrentWriters,
}

impl Target {
    /// Every target, in the order reports list them.
    pub const ALL: [Target; 18] = [
        Target::Demo,
        Target::Strokes,
        Target::Drawing,
        Target::Config,
        Target::Sweep,
        Target::SealedModel,
        Target::UnsealedModel,
        Target::ResealedGraph,
        Target::SealedMaml,
        Target::Dynamics,
        Target::GateRecord,
        Target::DataSet,
        Target::Cli,
        Target::NestedSvg,
        Target::CutJsonl,
        Target::DamagedCheckpoint,
        Target::UnboundedFile,
        Target::ConcurrentWriters,
    ];

    /// True for the targets whose every mutant is damage to a sealed file.
    pub fn is_sealed(self) -> bool {
        matches!(self, Target::SealedModel | Target::SealedMaml)
    }

    /// How often a case picks the target, per 1000: the cheap parsers most,
    /// the model loads (tract planning, ~0.1 s) least.
    fn weight(self) -> u32 {
        match self {
            Target::Demo => 100,
            Target::Strokes => 110,
            Target::Drawing => 100,
            Target::Config => 150,
            Target::Sweep => 160,
            Target::SealedModel => 165,
            Target::ResealedGraph => 30,
            Target::UnsealedModel => 5,
            Target::SealedMaml => 30,
            Target::Dynamics => 45,
            Target::GateRecord => 30,
            // A tract plan per case (~0.1 s), and a process per case.
            Target::DataSet => 3,
            Target::Cli => 2,
            Target::NestedSvg => 20,
            Target::CutJsonl => 20,
            Target::DamagedCheckpoint => 15,
            Target::UnboundedFile => 10,
            Target::ConcurrentWriters => 5,
        }
    }

    fn pick(rng: &mut ChaCha8Rng) -> Target {
        let mut r = rng.gen_range(0..1000);
        for t in Target::ALL {
            if r < t.weight() {
                return t;
            }
            r -= t.weight();
        }
        unreachable!("the weights sum to 1000")
    }
}

/// The unmutated inputs, loaded once.
pub struct Corpus {
    demo: String,
    strokes: String,
    /// SVG and JSON drawings (the fixtures of env/tests/fixtures/drawings).
    drawings: Vec<(String, icrl_env::data::user_drawing::DrawingFormat)>,
    config: String,
    sweep: String,
    sealed: Vec<u8>,
    unsealed: Vec<u8>,
    /// The sealed shipped MAML model.
    maml: Vec<u8>,
    /// The shipped models' `eval.json` texts (ICRL, MAML).
    records: [String; 2],
    /// The shipped model's backend-test data set: (file name, bytes).
    data_set: Vec<(String, Vec<u8>)>,
    /// `icrl-run` and `icrl-env`, beside this binary.
    binaries: [PathBuf; 2],
    policy: icrl_runtime::IcrlPolicy,
    root: PathBuf,
}

/// A stroke file written out by hand (three strokes of a made-up character).
const STROKES: &str = "START\n10.5,-20.25,0\n12,-22,16\n14.75,-25.5,33\n18,-27,50\nBREAK\n30,-10,66\n31,-40,83\n32,-70,100\nBREAK\n50,-50,116\n60,-50,133\n70,-52,150\n80,-55,166\nBREAK\n";

/// The `--dynamics` strings a dynamics case mutates.
const DYNAMICS: [&str; 4] =
    ["rotation=30,zoom=1.1", "shear=0.2,shift=0.1:-0.05", "rotation=-12.5", "zoom=0.9,rotation=3"];

/// The `--set` overrides a config case may apply.
const OVERRIDES: [&str; 6] = [
    "optim.lr=3e-4",
    "data.n=16",
    "model.n_layer=1",
    "data.sequence.input_noise_max=0.05",
    "eval.tasks=10",
    "seed=3",
];

impl Corpus {
    /// Reads the inputs from the repository at `root`.
    pub fn load(root: &Path) -> anyhow::Result<Corpus> {
        let read = |p: &str| {
            std::fs::read_to_string(root.join(p)).map_err(|e| anyhow::anyhow!("{p}: {e}"))
        };
        let sealed = std::fs::read(root.join("models/tiny-synthetic/model.onnx"))?;
        let unsealed = icrl_model_file::integrity::unsealed_body(&sealed)
            .ok_or_else(|| anyhow::anyhow!("the shipped model is not sealed"))?
            .to_vec();
        let policy = icrl_runtime::IcrlPolicy::from_bytes(&sealed, "shipped model")?;
        Ok(Corpus {
            demo: read("examples/demo.json")?,
            strokes: STROKES.to_string(),
            drawings: vec![
                (
                    read("env/tests/fixtures/drawings/a.svg")?,
                    icrl_env::data::user_drawing::DrawingFormat::Svg,
                ),
                (
                    read("env/tests/fixtures/drawings/s.svg")?,
                    icrl_env::data::user_drawing::DrawingFormat::Svg,
                ),
                (
                    read("env/tests/fixtures/drawings/x.json")?,
                    icrl_env::data::user_drawing::DrawingFormat::Json,
                ),
            ],
            config: read("trainer/configs/tiny.toml")?,
            sweep: read("sweeps/smoke.toml")?,
            sealed,
            unsealed,
            maml: std::fs::read(root.join("models/maml-tiny-synthetic/model.onnx"))?,
            records: [
                read("models/tiny-synthetic/eval.json")?,
                read("models/maml-tiny-synthetic/eval.json")?,
            ],
            data_set: data_set(&root.join("models/tiny-synthetic/test_data_set_0"))?,
            binaries: [sibling_binary("icrl-run")?, sibling_binary("icrl-env")?],
            policy,
            root: root.to_path_buf(),
        })
    }
}

/// The files of a backend-test data set, sorted by name.
fn data_set(dir: &Path) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))? {
        let path = entry?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        files.push((name, std::fs::read(&path)?));
    }
    files.sort();
    anyhow::ensure!(!files.is_empty(), "{} holds no data set", dir.display());
    Ok(files)
}

/// A binary of the workspace's build beside the running one (a test's
/// executable lives one folder down, in `deps/`).
pub fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let mut dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    if dir.ends_with("deps") {
        dir.pop();
    }
    let path = dir.join(name);
    anyhow::ensure!(
        path.is_file(),
        "{} is missing: the CLI cases run the workspace's binaries (cargo build --workspace --bins)",
        path.display()
    );
    Ok(path)
}

/// The command lines a CLI case mutates: fast commands over copies of the
/// inputs in the case's own folder (relative paths from it). Never `seal`,
/// `bless` or `check`, which rewrite model folders.
const COMMANDS: [(usize, &[&str]); 8] = [
    (0, &["--demo", "demo.json"]),
    (0, &["--model", "model.onnx", "--demo", "demo.json", "--png", "out.png"]),
    (0, &["info", "model.onnx"]),
    (0, &["eval", "--model", "model.onnx", "--tasks", "2", "--seed", "1", "--json"]),
    (0, &["eval", "--tasks", "2", "--attempts", "2", "--attempt-noise", "0.1"]),
    (1, &["demo", "--strokes", "x.json", "--dynamics", "rotation=30,zoom=1.1", "--out", "d.json"]),
    (1, &["render", "--demo", "demo.json", "--panel", "64", "--out", "r.png"]),
    (1, &["episodes", "--episodes", "2", "--seed", "3"]),
];

/// Flags a CLI case may insert.
const FLAGS: [&str; 18] = [
    "--model",
    "--demo",
    "--png",
    "--json",
    "--tasks",
    "--seed",
    "--split",
    "--pairing",
    "--attempts",
    "--attempt-noise",
    "--require-seal",
    "--help",
    "-V",
    "--strokes",
    "--dynamics",
    "--out",
    "--n",
    "--no-augment",
];

/// Values a CLI case may put in an argument's place. Of the absolute paths
/// only ones that cannot be written.
const ODD_ARGS: [&str; 16] = [
    "",
    "-1",
    "0",
    "nan",
    "inf",
    "-inf",
    "1e-300",
    "abc",
    "\u{2603}",
    "/",
    "/nonexistent/x",
    ".",
    "missing.json",
    "--",
    "-",
    "same",
];

/// A mutant of a command line: arguments dropped, repeated, swapped,
/// inserted, replaced by odd values, or damaged byte by byte.
fn mutate_args(args: &mut Vec<Vec<u8>>, rng: &mut ChaCha8Rng) {
    for _ in 0..1 + rng.gen_range(0..2) {
        let n = args.len();
        match rng.gen_range(0..6) {
            0 if n > 0 => {
                args.remove(rng.gen_range(0..n));
            }
            1 if n > 0 => {
                let i = rng.gen_range(0..n);
                args.insert(i, args[i].clone());
            }
            2 if n > 1 => args.swap(rng.gen_range(0..n), rng.gen_range(0..n)),
            3 => {
                let flag = FLAGS.choose(rng).expect("non-empty").as_bytes().to_vec();
                args.insert(rng.gen_range(0..=n), flag);
            }
            4 if n > 0 => {
                let odd = if rng.gen_bool(0.1) {
                    "x".repeat(5000)
                } else {
                    ODD_ARGS.choose(rng).expect("non-empty").to_string()
                };
                args[rng.gen_range(0..n)] = odd.into_bytes();
            }
            _ if n > 0 => {
                let i = rng.gen_range(0..n);
                mutate_bytes(&mut args[i], rng);
            }
            _ => {}
        }
    }
    // A damaged path must not reach outside the case's folder: an absolute
    // path that could be written loses its leading slash. A NUL byte cannot
    // be passed to a process (nor typed by a user): it goes too.
    for a in args.iter_mut() {
        a.retain(|&b| b != 0);
        while a.first() == Some(&b'/') && !(a == b"/" || a.starts_with(b"/nonexistent/")) {
            a.remove(0);
        }
    }
}

/// Runs a command line in `dir` as a process, by its exit.
fn run_cli(binary: &Path, args: &[Vec<u8>], dir: &Path) -> Outcome {
    use std::os::unix::ffi::OsStrExt;
    let mut cmd = std::process::Command::new(binary);
    cmd.args(args.iter().map(|a| std::ffi::OsStr::from_bytes(a)))
        .current_dir(dir)
        .env_remove("OMNIGLOT_DIR")
        .env_remove("ICRL_REQUIRE_SEAL")
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => return Outcome::Panicked(format!("cannot start {}: {e}", binary.display())),
    };
    let stderr = child.stderr.take();
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(mut s) = stderr {
            let _ = std::io::Read::read_to_string(&mut s, &mut text);
        }
        text
    });
    let start = std::time::Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) if start.elapsed() > std::time::Duration::from_secs(60) => {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            Ok(None) => std::thread::sleep(std::time::Duration::from_millis(5)),
            Err(e) => return Outcome::Panicked(format!("waiting for the process: {e}")),
        }
    };
    let stderr = reader.join().unwrap_or_default();
    let last = stderr.lines().last().unwrap_or_default().to_string();
    match status.map(|s| s.code()) {
        None => Outcome::Panicked("hung: killed after 60 s".into()),
        Some(Some(0)) => Outcome::Accepted,
        Some(Some(1..=3)) => Outcome::Refused(Cause::Validation),
        Some(Some(101)) => Outcome::Panicked(format!("exit 101: {last}")),
        Some(code) => Outcome::Panicked(format!("exit {code:?}: {last}")),
    }
}

/// The RNG of case `index` of the run seeded `seed`.
fn case_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// A strange value for a JSON or TOML field.
fn odd_json(rng: &mut ChaCha8Rng) -> Value {
    match rng.gen_range(0..10) {
        0 => Value::Null,
        1 => Value::Bool(rng.gen()),
        2 => serde_json::json!(1e308),
        3 => serde_json::json!(-1e308),
        4 => serde_json::json!(u64::MAX),
        5 => serde_json::json!(-1),
        6 => serde_json::json!(0),
        7 => Value::String(
            ["", "NaN", "inf", "-inf", "1e999", "\u{0}"]
                .choose(rng)
                .expect("non-empty")
                .to_string(),
        ),
        8 => Value::Array(vec![]),
        _ => serde_json::json!({}),
    }
}

/// Visits a random node of `v` and mutates it: deletes a key or element,
/// swaps its type, sets a strange value, or scales a number.
fn mutate_json(v: &mut Value, rng: &mut ChaCha8Rng, depth: usize) {
    let descend = depth < 6 && rng.gen_bool(0.7);
    match v {
        Value::Object(map) if !map.is_empty() => {
            let keys: Vec<String> = map.keys().cloned().collect();
            let k = keys.choose(rng).expect("non-empty").clone();
            if descend {
                mutate_json(map.get_mut(&k).expect("key exists"), rng, depth + 1);
            } else if rng.gen_bool(0.5) {
                map.remove(&k);
            } else {
                map.insert(k, odd_json(rng));
            }
        }
        Value::Array(items) if !items.is_empty() => {
            let i = rng.gen_range(0..items.len());
            if descend {
                mutate_json(&mut items[i], rng, depth + 1);
            } else {
                match rng.gen_range(0..3) {
                    0 => {
                        items.remove(i);
                    }
                    1 => items.truncate(i),
                    _ => items[i] = odd_json(rng),
                }
            }
        }
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(0.0);
            *v = match rng.gen_range(0..3) {
                0 => serde_json::json!(x * 1e6),
                1 => serde_json::json!(-x),
                _ => odd_json(rng),
            };
        }
        _ => *v = odd_json(rng),
    }
}

/// A mutant of a text input: structure-aware (JSON or TOML values) or bytes.
fn mutate_text(
    text: &str,
    rng: &mut ChaCha8Rng,
    structured: impl Fn(&str, &mut ChaCha8Rng) -> Option<String>,
) -> String {
    if rng.gen_bool(0.6) {
        if let Some(s) = structured(text, rng) {
            return s;
        }
    }
    let mut b = text.as_bytes().to_vec();
    mutate_bytes(&mut b, rng);
    String::from_utf8_lossy(&b).into_owned()
}

fn json_mutant(text: &str, rng: &mut ChaCha8Rng) -> Option<String> {
    let mut v: Value = serde_json::from_str(text).ok()?;
    for _ in 0..rng.gen_range(1..4) {
        mutate_json(&mut v, rng, 0);
    }
    Some(v.to_string())
}

fn toml_mutant(text: &str, rng: &mut ChaCha8Rng) -> Option<String> {
    let t: toml::Value = toml::from_str(text).ok()?;
    let mut v = serde_json::to_value(&t).ok()?;
    for _ in 0..rng.gen_range(1..3) {
        mutate_json(&mut v, rng, 0);
    }
    // Values TOML cannot hold (null, huge integers) make the mutant unwritable: use bytes then.
    let back: toml::Value = serde_json::from_value(v).ok()?;
    toml::to_string(&back).ok()
}

fn verdict<T, E>(r: Result<T, E>) -> Outcome {
    if r.is_ok() {
        Outcome::Accepted
    } else {
        Outcome::Refused(Cause::Validation)
    }
}

/// A refusal by the runtime, by cause, telling caught panics apart.
fn runtime_refusal(e: &icrl_runtime::Error) -> Outcome {
    use icrl_runtime::Error as E;
    match e {
        E::Panicked { .. } => Outcome::CaughtPanic,
        E::Damaged { .. } | E::Unsealed { .. } => Outcome::Refused(Cause::Seal),
        E::NotOnnx { .. } | E::Model { .. } | E::Tract(_) => Outcome::Refused(Cause::Tract),
        _ => Outcome::Refused(Cause::Validation),
    }
}

fn runtime_verdict<T>(r: Result<T, icrl_runtime::Error>) -> Outcome {
    match r {
        Ok(_) => Outcome::Accepted,
        Err(e) => runtime_refusal(&e),
    }
}

/// Runs case `index` of the run seeded `seed` on a target of its own choosing.
pub fn run_case(corpus: &Corpus, seed: u64, index: u64) -> (Target, Outcome) {
    let mut rng = case_rng(seed, index);
    let target = Target::pick(&mut rng);
    (target, run_target(corpus, target, &mut rng))
}

/// Runs one mutant of `target`'s input.
pub fn run_target(corpus: &Corpus, target: Target, rng: &mut ChaCha8Rng) -> Outcome {
    match target {
        Target::Demo => {
            let text = mutate_text(&corpus.demo, rng, json_mutant);
            contained(|| {
                runtime_verdict(
                    icrl_env::DemoFile::parse(&text, "fuzzed demo")
                        .map_err(icrl_runtime::Error::from)
                        .and_then(|d| icrl_runtime::run_demo(&corpus.policy, &d)),
                )
            })
        }
        Target::Strokes => {
            let text = mutate_text(&corpus.strokes, rng, |_, _| None);
            contained(|| {
                verdict(icrl_env::data::stroke_file::parse(&text, "fuzzed strokes").and_then(|s| {
                    icrl_env::data::stroke_file::to_drawing(&s).validate().map(|_| ())
                }))
            })
        }
        Target::Drawing => {
            let (original, format) = corpus.drawings.choose(rng).expect("non-empty");
            let text = mutate_text(original, rng, |t, r| {
                if *format == icrl_env::data::user_drawing::DrawingFormat::Json {
                    json_mutant(t, r)
                } else {
                    None
                }
            });
            contained(|| {
                verdict(
                    icrl_env::data::user_drawing::parse_drawing(&text, *format, "fuzzed drawing")
                        .and_then(|d| {
                            icrl_env::data::user_drawing::demo_from_drawings(
                                &d,
                                None,
                                icrl_env::Dynamics::IDENTITY,
                                &icrl_env::EnvConfig::default(),
                                0,
                                String::new(),
                            )
                            .map(|_| ())
                        }),
                )
            })
        }
        Target::Config => {
            let text = mutate_text(&corpus.config, rng, toml_mutant);
            let mut set = OVERRIDES.choose(rng).expect("non-empty").as_bytes().to_vec();
            if rng.gen_bool(0.5) {
                mutate_bytes(&mut set, rng);
            }
            let set = String::from_utf8_lossy(&set).into_owned();
            contained(|| {
                verdict(
                    icrl_trainer::config::TrainConfig::from_toml(&text, "fuzzed config")
                        .and_then(|c| c.with_overrides(&[set])),
                )
            })
        }
        Target::Sweep => {
            let text = mutate_text(&corpus.sweep, rng, toml_mutant);
            let file = corpus.root.join("sweeps/fuzzed.toml");
            contained(|| {
                verdict(
                    icrl_sweep::spec::SweepFile::parse(&text, "fuzzed sweep")
                        .and_then(|s| icrl_sweep::Plan::expand(s, &file, &corpus.root)),
                )
            })
        }
        Target::SealedModel => {
            let mut b = corpus.sealed.clone();
            mutate_bytes(&mut b, rng);
            while b == corpus.sealed {
                mutate_bytes(&mut b, rng); // an edit that wrote the byte already there
            }
            contained(|| match icrl_runtime::IcrlPolicy::from_bytes(&b, "fuzzed sealed model") {
                Ok(_) => Outcome::DamageAccepted,
                Err(e) => runtime_refusal(&e),
            })
        }
        Target::UnsealedModel => {
            let mut b = corpus.unsealed.clone();
            mutate_bytes(&mut b, rng);
            contained(|| match icrl_runtime::IcrlPolicy::from_bytes(&b, "fuzzed unsealed model") {
                Ok(p) => match icrl_env::DemoFile::parse(&corpus.demo, "demo") {
                    Ok(d) => runtime_verdict(icrl_runtime::run_demo(&p, &d)),
                    Err(_) => Outcome::Refused(Cause::Validation),
                },
                Err(e) => runtime_refusal(&e),
            })
        }
        Target::ResealedGraph => {
            let Some(b) = crate::graph_mutants::mutant(&corpus.unsealed, rng) else {
                return Outcome::Refused(Cause::Validation);
            };
            contained(|| match icrl_runtime::IcrlPolicy::from_bytes(&b, "re-sealed graph") {
                Ok(p) => match icrl_env::DemoFile::parse(&corpus.demo, "demo") {
                    Ok(d) => runtime_verdict(icrl_runtime::run_demo(&p, &d)),
                    Err(_) => Outcome::Refused(Cause::Validation),
                },
                Err(e) => runtime_refusal(&e),
            })
        }
        Target::SealedMaml => {
            let mut b = corpus.maml.clone();
            mutate_bytes(&mut b, rng);
            while b == corpus.maml {
                mutate_bytes(&mut b, rng);
            }
            contained(|| {
                match icrl_runtime::MamlPolicy::from_bytes(&b, "fuzzed sealed MAML model") {
                    Ok(_) => Outcome::DamageAccepted,
                    Err(e) => runtime_refusal(&e),
                }
            })
        }
        Target::Dynamics => {
            let original = DYNAMICS.choose(rng).expect("non-empty");
            let text = mutate_text(original, rng, |_, _| None);
            contained(|| verdict(icrl_env::data::user_drawing::parse_dynamics(&text)))
        }
        Target::GateRecord => {
            let icrl = rng.gen_bool(0.7);
            let original = &corpus.records[usize::from(!icrl)];
            let text = mutate_text(original, rng, json_mutant);
            let path = Path::new("fuzzed/eval.json");
            let opts = icrl_runtime::report::check::CheckOptions::default();
            contained(|| {
                runtime_verdict(icrl_runtime::report::check::read_recorded(
                    &text, path, icrl, &opts,
                ))
            })
        }
        Target::DataSet => {
            let mut files = corpus.data_set.clone();
            let i = rng.gen_range(0..files.len());
            mutate_bytes(&mut files[i].1, rng);
            contained(|| {
                let dir = match tempfile::tempdir() {
                    Ok(d) => d,
                    Err(e) => return Outcome::Panicked(format!("no temporary folder: {e}")),
                };
                let set = dir.path().join("test_data_set_0");
                let written = std::fs::create_dir(&set).and_then(|_| {
                    files.iter().try_for_each(|(name, b)| std::fs::write(set.join(name), b))
                });
                if let Err(e) = written {
                    return Outcome::Panicked(format!("cannot write the data set: {e}"));
                }
                let onnx = corpus.root.join("models/tiny-synthetic/model.onnx");
                runtime_verdict(icrl_runtime::data_set_replay::replay_data_set(&onnx, &set))
            })
        }
        Target::Cli => {
            let (binary, template) = COMMANDS.choose(rng).expect("non-empty");
            let mut args: Vec<Vec<u8>> = template.iter().map(|a| a.as_bytes().to_vec()).collect();
            mutate_args(&mut args, rng);
            let dir = match tempfile::tempdir() {
                Ok(d) => d,
                Err(e) => return Outcome::Panicked(format!("no temporary folder: {e}")),
            };
            let inputs = [
                ("demo.json", corpus.demo.as_bytes()),
                ("model.onnx", &corpus.sealed[..]),
                ("x.json", corpus.drawings[2].0.as_bytes()),
            ];
            for (name, bytes) in inputs {
                if let Err(e) = std::fs::write(dir.path().join(name), bytes) {
                    return Outcome::Panicked(format!("cannot write {name}: {e}"));
                }
            }
            run_cli(&corpus.binaries[*binary], &args, dir.path())
        }
        Target::NestedSvg => crate::fuzz_files::nested_svg(rng),
        Target::CutJsonl => crate::fuzz_files::cut_jsonl(rng),
        Target::DamagedCheckpoint => crate::fuzz_files::damaged_checkpoint(rng),
        Target::UnboundedFile => crate::fuzz_files::unbounded_file(rng),
        Target::ConcurrentWriters => crate::fuzz_files::concurrent_writers(rng),
    }
}

/// Counts of one run.
#[derive(Debug, Clone, Default)]
pub struct Tally {
    /// Cases run.
    pub cases: u64,
    /// Per target: (cases, accepted, refused).
    pub per_target: std::collections::BTreeMap<Target, (u64, u64, u64)>,
    /// Per target and cause: refusals (caught panics count as tract's).
    pub causes: std::collections::BTreeMap<(Target, Cause), u64>,
    /// Refusals that were panics inside tract caught at the boundary.
    pub caught_panics: u64,
    /// The failing cases: (index, target, outcome).
    pub failures: Vec<(u64, Target, Outcome)>,
}

impl Tally {
    fn add(&mut self, index: u64, target: Target, outcome: Outcome) {
        self.cases += 1;
        let e = self.per_target.entry(target).or_default();
        e.0 += 1;
        match &outcome {
            Outcome::Accepted => e.1 += 1,
            Outcome::Refused(c) => {
                e.2 += 1;
                *self.causes.entry((target, *c)).or_default() += 1;
            }
            Outcome::CaughtPanic => {
                e.2 += 1;
                self.caught_panics += 1;
                *self.causes.entry((target, Cause::Tract)).or_default() += 1;
            }
            _ => self.failures.push((index, target, outcome)),
        }
    }

    fn merge(&mut self, other: Tally) {
        self.cases += other.cases;
        self.caught_panics += other.caught_panics;
        for (t, (n, a, r)) in other.per_target {
            let e = self.per_target.entry(t).or_default();
            e.0 += n;
            e.1 += a;
            e.2 += r;
        }
        for (k, n) in other.causes {
            *self.causes.entry(k).or_default() += n;
        }
        self.failures.extend(other.failures);
        self.failures.sort_by_key(|f| f.0);
    }
}

/// Runs cases `start..start + cases` on `threads` threads; `on_case` is called
/// after each (for a progress bar). With `trace` each worker `w` writes the
/// index of the case it is about to run to `<trace>.w<w>` first: a crash that
/// takes the whole process down (a segfault, an abort) then names its case,
/// for `--start`.
pub fn run(
    corpus: Arc<Corpus>,
    seed: u64,
    start: u64,
    cases: u64,
    threads: usize,
    on_case: Arc<dyn Fn() + Send + Sync>,
    trace: Option<std::path::PathBuf>,
) -> Tally {
    icrl_runtime::guard::silence_caught_panics();
    let threads = threads.max(1) as u64;
    let handles: Vec<_> = (0..threads)
        .map(|w| {
            let (corpus, on_case) = (corpus.clone(), on_case.clone());
            let trace = trace.as_ref().map(|p| {
                let mut name = p.as_os_str().to_owned();
                name.push(format!(".w{w}"));
                std::path::PathBuf::from(name)
            });
            std::thread::spawn(move || {
                let mut tally = Tally::default();
                let mut i = start + w;
                while i < start + cases {
                    if let Some(t) = &trace {
                        // Best effort: a trace that cannot be written does not stop the run.
                        let _ = std::fs::write(t, format!("{i}\n"));
                    }
                    let (t, o) = run_case(&corpus, seed, i);
                    tally.add(i, t, o);
                    on_case();
                    i += threads;
                }
                tally
            })
        })
        .collect();
    let mut total = Tally::default();
    for h in handles {
        total.merge(h.join().expect("a fuzz worker panicked outside a case"));
    }
    total
}
