//! What a test does when an input it needs is missing (the Omniglot data,
//! Slurm, a browser): outside CI it skips with a printed notice; in CI
//! (`CI` set, as `.ci/run` runs) it fails, because CI installs or provides
//! every input and a test that passes by skipping there would hide a broken
//! install step.

use std::path::PathBuf;

/// Whether this process runs under CI (the `CI` variable is set and not
/// `false` or `0`).
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !matches!(v.trim(), "" | "0" | "false"))
}

/// The Omniglot folder for a test (`OMNIGLOT_DIR`, empty counting as unset), or `None` after a
/// printed notice naming `what` is skipped.
///
/// # Panics
/// Under CI when `OMNIGLOT_DIR` is unset.
pub fn omniglot_dir(what: &str) -> Option<PathBuf> {
    match std::env::var_os("OMNIGLOT_DIR").filter(|d| !d.is_empty()) {
        Some(d) => Some(PathBuf::from(d)),
        None => {
            missing(what, "OMNIGLOT_DIR is unset");
            None
        }
    }
}

/// Reports a missing input of the test `what`: a notice outside CI.
///
/// # Panics
/// Under CI.
pub fn missing(what: &str, why: &str) {
    assert!(!in_ci(), "{what}: {why}, and CI must provide it (.ci/run)");
    eprintln!("NOTICE: skipping {what}: {why}");
}
