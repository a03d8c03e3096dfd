//! What a run folder holds, and the rules that keep one run's files from
//! being lost to another: a fresh run refuses a folder that holds a run
//! unless told to replace it, and a resume refuses settings that differ from
//! the run's own.

use std::path::Path;

use crate::config::TrainConfig;
use crate::error::{Error, Result};

/// The lock a training process holds on its run folder for the whole run,
/// so that two processes never write one run (two fresh runs into one
/// empty folder, two resumes of one run). Not a run file: `--force` keeps it.
pub const LOCK_FILE: &str = ".run.lock";

/// Takes the run folder's lock ([`LOCK_FILE`]), or says who holds it.
pub fn lock(out: &Path) -> Result<icrl_env::shared::lock::FileLock> {
    use icrl_env::shared::lock::{FileLock, LockFailure};
    let path = out.join(LOCK_FILE);
    FileLock::acquire(&path).map_err(|e| match e {
        LockFailure::Held(holder) => Error::RunBusy { path: out.display().to_string(), holder },
        LockFailure::Io(e) => Error::File {
            path: path.display().to_string(),
            reason: format!("cannot lock the run folder: {e}"),
        },
    })
}

/// The files and folders a training run writes into its folder.
pub const RUN_FILES: [&str; 7] = [
    "config.toml",
    "metrics.jsonl",
    "latest.json",
    "checkpoints",
    "curves.png",
    "pretext.json",
    "pretext.png",
];

/// Settings a resume may change: where and on how many threads it runs, and
/// how often and on how many tasks it evaluates. None of them changes the
/// weights a step computes from the same data (up to floating-point
/// reduction order).
pub const RESUMABLE_CHANGES: [&str; 3] = ["threads", "device", "eval"];

/// The run files present in `out`, in [`RUN_FILES`] order.
pub fn run_files_in(out: &Path) -> Vec<&'static str> {
    RUN_FILES.iter().copied().filter(|f| out.join(f).exists()).collect()
}

/// Refuses a fresh run into a folder that holds one; with `overwrite`,
/// deletes that run's files (only [`RUN_FILES`]: anything else in the folder
/// is the user's).
pub fn prepare_fresh(out: &Path, overwrite: bool) -> Result<()> {
    let found = run_files_in(out);
    if found.is_empty() {
        return Ok(());
    }
    if !overwrite {
        return Err(Error::RunExists { path: out.display().to_string(), found: found.join(", ") });
    }
    for f in found {
        let p = out.join(f);
        let removed =
            if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
        removed.map_err(|e| Error::File {
            path: p.display().to_string(),
            reason: format!("cannot remove the old run's file: {e}"),
        })?;
    }
    Ok(())
}

/// Removes what writers killed before their rename left behind in the run
/// folder and its checkpoints: the temporary files of atomic writes
/// (`.NAME.PID.tmp`) and of tensor saves (`NAME.safetensors.tmp`). Called
/// under the run's lock, when no other writer can own one. Returns how many
/// were removed.
pub fn remove_stale_temp_files(out: &Path) -> usize {
    let is_temp = |name: &str| {
        (name.starts_with('.') && name.ends_with(".tmp")) || name.ends_with(".safetensors.tmp")
    };
    let mut dirs = vec![out.to_path_buf()];
    if let Ok(entries) = std::fs::read_dir(out.join("checkpoints")) {
        dirs.extend(entries.flatten().map(|e| e.path()).filter(|p| p.is_dir()));
    }
    let mut removed = 0;
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if is_temp(&name) && e.path().is_file() && std::fs::remove_file(e.path()).is_ok() {
                removed += 1;
            }
        }
    }
    removed
}

/// Every setting in which `now` differs from `run` (the run's recorded
/// configuration), as `key: run's value -> now's value`, leaving out
/// [`RESUMABLE_CHANGES`].
pub fn config_differences(run: &TrainConfig, now: &TrainConfig) -> Vec<String> {
    let (a, b) = (
        serde_json::to_value(run).expect("a config serialises"),
        serde_json::to_value(now).expect("a config serialises"),
    );
    let mut out = Vec::new();
    diff("", &a, &b, &mut out);
    out
}

fn diff(key: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    if RESUMABLE_CHANGES.contains(&key) {
        return;
    }
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            let null = serde_json::Value::Null;
            for k in keys {
                let sub = if key.is_empty() { k.clone() } else { format!("{key}.{k}") };
                diff(&sub, x.get(k).unwrap_or(&null), y.get(k).unwrap_or(&null), out);
            }
        }
        _ if a != b => out.push(format!("{key}: {a} in the run, {b} now")),
        _ => {}
    }
}

/// Refuses a resume of the run recorded with `run` under `now`, listing the
/// differences.
pub fn check_resume(out: &Path, run: &TrainConfig, now: &TrainConfig) -> Result<()> {
    let d = config_differences(run, now);
    if d.is_empty() {
        return Ok(());
    }
    Err(Error::ResumeMismatch { path: out.display().to_string(), differences: d.join("; ") })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_name_each_changed_key_but_not_the_resumable_ones() {
        let run = TrainConfig::default();
        let mut now = run.clone();
        assert!(config_differences(&run, &now).is_empty());
        now.threads = run.threads + 3;
        now.eval.every = run.eval.every + 1;
        assert!(config_differences(&run, &now).is_empty(), "threads and eval may change");
        now.seed = run.seed + 1;
        now.optim.lr *= 2.0;
        let d = config_differences(&run, &now);
        assert_eq!(d.len(), 2, "{d:?}");
        assert!(d[0].starts_with("optim.lr: ") && d[1].starts_with("seed: "), "{d:?}");
        assert!(d[1].contains(&format!("{} in the run, {} now", run.seed, now.seed)), "{d:?}");
    }

    #[test]
    fn a_killed_writers_temporary_files_are_removed_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let ckpt = dir.path().join("checkpoints/step_000010");
        std::fs::create_dir_all(&ckpt).unwrap();
        for f in [".model.onnx.4242.tmp", "weights.safetensors.tmp", "model.onnx", "notes.tmp"] {
            std::fs::write(ckpt.join(f), b"x").unwrap();
        }
        std::fs::write(dir.path().join(".metrics.jsonl.17.tmp"), b"x").unwrap();
        std::fs::write(dir.path().join("mine.txt"), b"x").unwrap();
        assert_eq!(remove_stale_temp_files(dir.path()), 3);
        assert!(ckpt.join("model.onnx").exists() && ckpt.join("notes.tmp").exists());
        assert!(dir.path().join("mine.txt").exists());
        assert!(!ckpt.join(".model.onnx.4242.tmp").exists());
    }

    #[test]
    fn a_fresh_run_refuses_a_folder_with_a_run_and_force_removes_only_run_files() {
        let dir = tempfile::tempdir().unwrap();
        prepare_fresh(dir.path(), false).unwrap();
        std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
        prepare_fresh(dir.path(), false).unwrap();
        std::fs::write(dir.path().join("config.toml"), "x").unwrap();
        std::fs::create_dir_all(dir.path().join("checkpoints/step_000001")).unwrap();
        let err = prepare_fresh(dir.path(), false).unwrap_err();
        assert!(matches!(err, Error::RunExists { .. }), "{err}");
        assert!(
            err.to_string().contains("config.toml, checkpoints") && err.is_bad_input(),
            "{err}"
        );
        assert!(dir.path().join("config.toml").exists(), "nothing removed without --force");
        prepare_fresh(dir.path(), true).unwrap();
        assert_eq!(run_files_in(dir.path()), Vec::<&str>::new());
        assert!(dir.path().join("notes.txt").exists(), "a user's own file is kept");
    }
}
