//! Whether a model file must carry the integrity seal ([`icrl_model_file::integrity`])
//! to load. An unsealed file is an export from before sealing: damage to it
//! cannot be detected, so a deployment that wants every file checked says so,
//! with [`SealRule::Required`], `icrl-run --require-seal`, Python's
//! `require_seal=True` or the environment variable [`REQUIRE_SEAL_ENV`], which
//! every entry point reads.

use crate::error::{Error, Result};

/// The environment variable that makes every entry point require the seal:
/// `1`, `true` or `yes` require it; unset, empty, `0`, `false` or `no` do not.
pub const REQUIRE_SEAL_ENV: &str = "ICRL_REQUIRE_SEAL";

/// What happens to a file that carries no seal. A damaged sealed file is
/// refused under every rule.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum SealRule {
    /// It loads, with `ModelInfo::digest == None`; the caller warns.
    #[default]
    Optional,
    /// It is refused ([`Error::Unsealed`]).
    Required,
}

impl SealRule {
    /// The rule [`REQUIRE_SEAL_ENV`] sets; a value that is not one of the
    /// documented ones is bad input, not silently "off".
    pub fn from_env() -> Result<SealRule> {
        match std::env::var(REQUIRE_SEAL_ENV) {
            Err(std::env::VarError::NotPresent) => Ok(SealRule::Optional),
            Err(std::env::VarError::NotUnicode(v)) => {
                Err(Error::BadInput(format!("{REQUIRE_SEAL_ENV}={v:?} is not valid: use 1 or 0")))
            }
            Ok(v) => SealRule::parse(&v).ok_or_else(|| {
                Error::BadInput(format!(
                    "{REQUIRE_SEAL_ENV}={v:?} is not valid: use 1 (require the seal) or 0"
                ))
            }),
        }
    }

    /// [`SealRule::Required`] when `require` is set (a flag), else the
    /// environment's rule.
    pub fn required_or_env(require: bool) -> Result<SealRule> {
        if require {
            Ok(SealRule::Required)
        } else {
            SealRule::from_env()
        }
    }

    /// The rule a value of [`REQUIRE_SEAL_ENV`] names.
    pub fn parse(value: &str) -> Option<SealRule> {
        match value.trim().to_ascii_lowercase().as_str() {
            "" | "0" | "false" | "no" => Some(SealRule::Optional),
            "1" | "true" | "yes" => Some(SealRule::Required),
            _ => None,
        }
    }
}

/// The warning every entry point gives when it accepts an unsealed file.
pub fn unsealed_warning(path: &str) -> String {
    format!(
        "{path} carries no integrity seal (exported before sealing), so damage to it cannot be \
         detected; `icrl-run seal {path}` adds one after replaying its test data set, and \
         {REQUIRE_SEAL_ENV}=1 refuses such files"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_values_parse_and_others_do_not() {
        for v in ["", "0", "false", "No", " no "] {
            assert_eq!(SealRule::parse(v), Some(SealRule::Optional), "{v:?}");
        }
        for v in ["1", "true", "YES"] {
            assert_eq!(SealRule::parse(v), Some(SealRule::Required), "{v:?}");
        }
        for v in ["2", "on", "required", "1 1"] {
            assert_eq!(SealRule::parse(v), None, "{v:?}");
        }
    }
}
