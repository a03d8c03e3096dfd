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
    /// A sealed model file whose bytes no longer match its digest (see
    /// [`icrl_model_file::integrity`]): it is refused, not run.
    #[error("{path} is refused: {reason}")]
    Damaged {
        /// The file.
        path: String,
        /// What the seal check found.
        reason: String,
    },
    /// A file without the integrity seal where the seal is required
    /// ([`crate::SealRule::Required`]).
    #[error("{path} is refused: it carries no integrity seal, so damage to it cannot be detected, and the seal is required here (--require-seal, ICRL_REQUIRE_SEAL=1 or require_seal=True); `icrl-run seal` adds one after replaying the file's test data set")]
    Unsealed {
        /// The file.
        path: String,
    },
    /// A model refused under `--trusted-key`: unsigned, signed by another
    /// key, or not the bytes signed.
    #[error("{path} is refused: {reason}")]
    Untrusted {
        /// The file.
        path: String,
        /// What the signature check found.
        reason: String,
    },
    /// tract rejected the model while loading or planning it.
    #[error("{path}: tract failed while {stage} the model: {reason}")]
    Model {
        /// The file.
        path: String,
        /// Loading or planning.
        stage: Stage,
        /// tract's message.
        reason: String,
    },
    /// tract panicked (a damaged or foreign model); caught at the boundary.
    #[error("{path}: tract panicked while {stage}: {message}")]
    Panicked {
        /// The file.
        path: String,
        /// Loading, planning or running.
        stage: Stage,
        /// The panic's message.
        message: String,
    },
    /// tract failed to run the model.
    #[error("tract: {0}")]
    Tract(String),
    /// Input that does not fit the model (shapes, horizon, image size).
    #[error("bad input: {0}")]
    BadInput(String),
    /// The environment rejected something.
    #[error(transparent)]
    Env(#[from] icrl_env::Error),
}

impl Error {
    /// True for errors caused by what a user gave (a file, a model, a value),
    /// which the CLIs report with exit code 2; false for internal failures.
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, Error::Tract(_))
    }
}

/// The runtime's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl From<tract_onnx::prelude::TractError> for Error {
    fn from(e: tract_onnx::prelude::TractError) -> Self {
        Error::Tract(format!("{e:#}"))
    }
}

/// Where in a model's life something failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Reading the ONNX protobuf and building tract's model from it.
    Load,
    /// Typing and optimising a plan for one part of the graph.
    Plan,
    /// Running a plan.
    Run,
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Stage::Load => "loading",
            Stage::Plan => "planning",
            Stage::Run => "running",
        })
    }
}
