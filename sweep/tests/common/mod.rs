//! Micro sweeps for the tests: a model small enough that a 20-step point
//! trains, exports and evaluates in seconds.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Overrides that shrink the tiny preset to a few seconds per point.
pub const MICRO_SET: &str = r#"
[set]
steps = 20
"eval.every" = 10
"eval.tasks" = 2
"eval.loss_sequences" = 2
"data.batch_size" = 4
"data.prefetch" = 1
"optim.warmup_steps" = 2
"model.n_layer" = 1
"model.n_embd" = 16
"model.n_head" = 2
"encoder.stem_channels" = 4
"encoder.stage_channels" = [4, 4, 4]

[eval]
tasks = 4
seed = 3
splits = ["test", "train"]
closeness = true
"#;

/// Writes `<root>/sweeps/<name>.toml`: `head` (name, grid, points...) then the micro overrides.
pub fn write_sweep(root: &Path, name: &str, head: &str) -> PathBuf {
    let file = root.join("sweeps").join(format!("{name}.toml"));
    std::fs::create_dir_all(file.parent().unwrap()).unwrap();
    std::fs::write(&file, format!("name = \"{name}\"\n{head}\n{MICRO_SET}")).unwrap();
    file
}

/// The binary under test.
pub fn exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_icrl-sweep"))
}

/// Runs `icrl-sweep ARGS --root ROOT`.
pub fn cli(root: &Path, args: &[&str]) -> Output {
    Command::new(exe()).args(args).arg("--root").arg(root).output().expect("icrl-sweep runs")
}

/// stdout and stderr of a finished command, for assertion messages.
pub fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}
