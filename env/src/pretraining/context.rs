//! Which episodes precede a training sequence's trial: the expert's
//! demonstrations (the paper's setting) or the model's own attempts.

use serde::{Deserialize, Serialize};

/// How a training sequence's earlier episodes come about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Context {
    /// Expert demonstrations, then the trial (the paper's setting).
    #[default]
    Demonstrations,
    /// No demonstration: every episode is an attempt at the same task played
    /// closed loop by the model being trained (no gradient), each with its
    /// true rewards in its step tokens; the targets of every episode are the
    /// expert's points, the ones its rewards measure.
    Attempts,
}

impl std::fmt::Display for Context {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Context::Demonstrations => "demonstrations",
            Context::Attempts => "attempts",
        })
    }
}
