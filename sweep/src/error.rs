//! The sweep's error type: every message names the sweep file, point or
//! summary file it is about.

use std::path::Path;

/// Everything that can go wrong planning, running or reporting a sweep.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The sweep file is malformed or names something impossible.
    #[error("{file}: {reason}")]
    Sweep {
        /// The sweep file.
        file: String,
        /// What is wrong.
        reason: String,
    },
    /// A point summary that cannot be trusted (truncated, foreign, another sweep's).
    #[error("{path}: {reason}; it is left as it is (move it away to rerun the point)")]
    BadSummary {
        /// The summary file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A file or folder could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        reason: String,
    },
    /// Another process holds the point's lock.
    #[error("point {id} is being run by another process ({holder})")]
    Busy {
        /// The point.
        id: String,
        /// What the lock file says of its holder.
        holder: String,
    },
    /// A point's training or evaluation failed.
    #[error("point {id}: {reason}")]
    Point {
        /// The point.
        id: String,
        /// The error.
        reason: String,
    },
    /// The scheduler (sbatch) refused or failed.
    #[error("scheduler: {0}")]
    Scheduler(String),
    /// The trainer rejected something.
    #[error(transparent)]
    Trainer(#[from] icrl_trainer::Error),
    /// The runtime rejected something.
    #[error(transparent)]
    Runtime(#[from] icrl_runtime::Error),
    /// The environment rejected something.
    #[error(transparent)]
    Env(#[from] icrl_env::Error),
}

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: &Path, e: impl std::fmt::Display) -> Error {
        Error::Io { path: path.display().to_string(), reason: e.to_string() }
    }

    /// Whether the error is the user's input (exit code 2) rather than a failure.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Error::Sweep { .. }
                | Error::BadSummary { .. }
                | Error::Trainer(icrl_trainer::Error::Config(_))
        )
    }
}

/// The sweep's result type.
pub type Result<T> = std::result::Result<T, Error>;
