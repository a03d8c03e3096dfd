//! The trainer's error type.

/// Everything that can stop training or export.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration that cannot run.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The environment rejected something.
    #[error(transparent)]
    Env(#[from] icrl_env::Error),
    /// A tensor operation failed.
    #[error("tensor error: {0}")]
    Candle(#[from] candle_core::Error),
    /// The loss (or a gradient) became NaN or infinite.
    #[error(
        "non-finite loss {loss} at step {step}: training stopped, the last good checkpoint is kept"
    )]
    NonFinite {
        /// The optimiser step.
        step: usize,
        /// The loss value.
        loss: f32,
    },
    /// A parameter became NaN or infinite (found before a checkpoint).
    #[error("parameter {name} is not finite at step {step}: training stopped, the checkpoint is not written, the last good one is kept")]
    NonFiniteParameter {
        /// The parameter.
        name: String,
        /// The optimiser step.
        step: usize,
    },
    /// Reading or writing a file.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A fresh run into a folder that already holds a run.
    #[error("{path} already holds a run ({found}): --resume continues it, --force replaces it, or choose another --out")]
    RunExists {
        /// The folder.
        path: String,
        /// The run files found in it.
        found: String,
    },
    /// Another process is writing the run in this folder (it holds the
    /// folder's lock, [`crate::run_folder::LOCK_FILE`]).
    #[error("{path} is being written by another training process ({holder}): wait for it, or choose another --out")]
    RunBusy {
        /// The folder.
        path: String,
        /// What the lock file says of its holder.
        holder: String,
    },
    /// A resume under settings that differ from those the run was trained with.
    #[error("{path} was trained under other settings, so resuming it would not continue the same run: {differences}")]
    ResumeMismatch {
        /// The folder.
        path: String,
        /// `key: the run's value, now's value`, separated by `; `.
        differences: String,
    },
    /// ONNX export or verification failed.
    #[error("ONNX export: {0}")]
    Export(String),
}

impl Error {
    /// True for errors caused by what a user gave (a configuration, a
    /// folder, a file, data the environment rejects), which the CLIs report
    /// with exit code 2.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Error::Config(_)
                | Error::Env(_)
                | Error::RunExists { .. }
                | Error::RunBusy { .. }
                | Error::ResumeMismatch { .. }
        )
    }
}

/// The trainer's result type.
pub type Result<T> = std::result::Result<T, Error>;
