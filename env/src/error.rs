//! The error type of the environment crate.

use std::path::PathBuf;

/// Everything that can go wrong in the environment: bad data files, bad
/// configuration, bad actions, bad demonstration files.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A stroke file line that does not parse.
    #[error("bad stroke file {path}: line {line}: {reason}")]
    BadStrokeFile {
        /// The file (inside an archive: `archive.zip!inner/path.txt`).
        path: String,
        /// 1-based line number.
        line: usize,
        /// What was wrong with it.
        reason: String,
    },
    /// The Omniglot folder, or an archive in it, is missing or unreadable.
    #[error("Omniglot data at {path}: {reason}")]
    Data {
        /// The folder or archive.
        path: PathBuf,
        /// What was wrong with it.
        reason: String,
    },
    /// A zip archive that cannot be read.
    #[cfg(feature = "omniglot")]
    #[error("corrupt archive {path}: {source}")]
    Archive {
        /// The archive.
        path: PathBuf,
        /// The zip error.
        #[source]
        source: zip::result::ZipError,
    },
    /// A PNG that cannot be decoded, or has an unexpected size.
    #[error("bad image {path}: {reason}")]
    BadImage {
        /// The image (inside an archive: `archive.zip!inner/path.png`).
        path: String,
        /// What was wrong with it.
        reason: String,
    },
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A configuration value outside what the environment supports.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A drawing that cannot be used (no strokes, non-finite points).
    #[error("invalid drawing: {0}")]
    InvalidDrawing(String),
    /// An action with a non-finite coordinate, or one so far out that the
    /// pen position or the reward it gives is not finite.
    #[error("invalid action {action:?}: every component must be finite, and the pen position and reward it gives too")]
    InvalidAction {
        /// The offending action, as (x, y, lift).
        action: [f32; 3],
    },
    /// `step` was called after the episode ended, or before `reset`.
    #[error("step called on a finished episode (call reset first)")]
    EpisodeOver,
    /// Two buffers or files disagree on a shape.
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    ShapeMismatch {
        /// What was being checked.
        what: String,
        /// The expected size.
        expected: usize,
        /// The size found.
        got: usize,
    },
    /// A policy failed or produced something unusable.
    #[error("policy error: {0}")]
    Policy(String),
    /// A policy was called with what it cannot take from its caller: a
    /// context past its block size, an action asked outside an episode.
    #[error("{0}")]
    BadCall(String),
    /// A user's drawing file (stroke file, SVG, JSON strokes) that cannot be used.
    #[error("bad drawing {path}: {reason}")]
    BadDrawingFile {
        /// The file (or the name given to text from memory).
        path: String,
        /// What was wrong with it.
        reason: String,
    },
    /// A demonstration file that cannot be used.
    #[error("bad demo file {path}: {reason}")]
    BadDemo {
        /// The file (or `<memory>`).
        path: String,
        /// What was wrong with it.
        reason: String,
    },
}

/// The environment crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }

    /// A policy's failure named by the evaluation task it happened in (task
    /// `i`, played with `seed`), so that a user can replay that one task;
    /// other errors are not the policy's and pass unchanged.
    pub fn at_task(self, i: usize, seed: u64) -> Self {
        match self {
            Error::Policy(msg) => Error::Policy(format!("task {i} (seed {seed}): {msg}")),
            other => other,
        }
    }
}
