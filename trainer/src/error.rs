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
    /// ONNX export or verification failed.
    #[error("ONNX export: {0}")]
    Export(String),
}

/// The trainer's result type.
pub type Result<T> = std::result::Result<T, Error>;
