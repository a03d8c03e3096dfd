//! The runtime's error type.

/// Everything that can go wrong loading or running a policy.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file cannot be read.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        reason: String,
    },
    /// The file is not a valid ONNX model (truncated, corrupt or not ONNX).
    #[error("{path} is not a readable ONNX model: {reason}")]
    NotOnnx {
        /// The file.
        path: String,
        /// The parser's message.
        reason: String,
    },
    /// A valid ONNX model that is not one of ours, or from a newer format.
    #[error("{path}: {reason}")]
    Foreign {
        /// The file.
        path: String,
        /// What is missing or unsupported.
        reason: String,
    },
    /// tract failed to optimise or run the model.
    #[error("tract: {0}")]
    Tract(String),
    /// Input that does not fit the model (shapes, horizon, image size).
    #[error("bad input: {0}")]
    BadInput(String),
    /// The environment rejected something.
    #[error(transparent)]
    Env(#[from] icrl_env::Error),
}

/// The runtime's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl From<tract_onnx::prelude::TractError> for Error {
    fn from(e: tract_onnx::prelude::TractError) -> Self {
        Error::Tract(format!("{e:#}"))
    }
}
