//! Loading model files as every subcommand does: the seal rule applied, a
//! warning for an unsealed file, either kind of policy, and under
//! `--trusted-key` only files signed by that key.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::Result;
use icrl_runtime::{IcrlPolicy, MamlPolicy, SealRule};

/// The public key (hex) every model must be signed by, when one is set.
static TRUSTED_KEY: OnceLock<Option<String>> = OnceLock::new();

/// Sets the trusted key from `--trusted-key FILE` or, without it, the file
/// that ICRL_TRUSTED_KEY names; with neither, models are not asked for a
/// signature.
pub fn set_trusted_key(file: Option<&Path>) -> Result<()> {
    let from_env =
        std::env::var_os("ICRL_TRUSTED_KEY").filter(|v| !v.is_empty()).map(PathBuf::from);
    let key = match file.map(Path::to_path_buf).or(from_env) {
        Some(f) => Some(icrl_runtime::signature::read_small(&f)?.trim().to_string()),
        None => None,
    };
    let _ = TRUSTED_KEY.set(key);
    Ok(())
}

/// Refuses `path` unless it is signed by the trusted key (when one is set).
pub fn check_trust(path: &Path) -> Result<()> {
    if let Some(Some(key)) = TRUSTED_KEY.get() {
        icrl_runtime::signature::verify_file(path, key)?;
    }
    Ok(())
}

/// Refuses a model built into the binary when a trusted key is set: it has
/// no signature file.
pub fn check_built_in(name: &str) -> Result<()> {
    if let Some(Some(_)) = TRUSTED_KEY.get() {
        return Err(icrl_runtime::Error::Untrusted {
            path: name.into(),
            reason: "a model built into the binary carries no signature: pass a signed file with --model".into(),
        }
        .into());
    }
    Ok(())
}

/// The ICRL policy at `model`, or the shipped default model.
pub fn load(model: &Option<PathBuf>, rule: SealRule) -> Result<IcrlPolicy> {
    Ok(match model {
        Some(p) => load_icrl(p, rule)?,
        None => {
            check_built_in(icrl_runtime::shipped::DEFAULT_MODEL_NAME)?;
            icrl_runtime::default_policy()?
        }
    })
}

/// Says so when a model file carries no seal: damage to it cannot be detected.
pub fn warn_unsealed(info: &icrl_runtime::ModelInfo, path: &Path) {
    if info.digest.is_none() {
        let path = path.display().to_string();
        eprintln!("warning: {}", icrl_runtime::seal_rule::unsealed_warning(&path));
    }
}

pub fn load_icrl(path: &Path, rule: SealRule) -> Result<IcrlPolicy> {
    check_trust(path)?;
    let p = IcrlPolicy::load_with(path, rule)?;
    warn_unsealed(p.info(), path);
    Ok(p)
}

pub fn load_maml(path: &Path, rule: SealRule) -> Result<MamlPolicy> {
    check_trust(path)?;
    let p = MamlPolicy::load_with(path, rule)?;
    warn_unsealed(p.info(), path);
    Ok(p)
}

/// Loads the bytes as either kind of policy and returns its metadata, and
/// for an ICRL policy which decoder runs it ([`IcrlPolicy::decoder_in_use`]).
pub fn load_any(
    bytes: &[u8],
    name: &str,
    rule: SealRule,
) -> Result<(icrl_runtime::ModelInfo, Option<String>), icrl_runtime::Error> {
    match IcrlPolicy::from_bytes_with(bytes, name, rule) {
        Ok(p) => Ok((p.info().clone(), Some(p.decoder_in_use().to_string()))),
        // An ICRL file refused for what its graph holds is reported as
        // such, not as "not a MAML policy".
        Err(icrl @ icrl_runtime::Error::Foreign { .. })
            if icrl_runtime::info::declared_kind(bytes, name)? == icrl_runtime::info::ICRL_KIND =>
        {
            Err(icrl)
        }
        Err(icrl_runtime::Error::Foreign { .. }) => {
            Ok((MamlPolicy::from_bytes_with(bytes, name, rule)?.info().clone(), None))
        }
        Err(e) => Err(e),
    }
}

/// `--require-seal` (or ICRL_REQUIRE_SEAL=1) with `--allow-unsealed` asks for
/// two opposite things.
pub fn refuse_contradiction(rule: SealRule, allow_unsealed: bool) -> Result<()> {
    if allow_unsealed && rule == SealRule::Required {
        return Err(icrl_runtime::Error::BadInput(
            "--allow-unsealed contradicts --require-seal (or ICRL_REQUIRE_SEAL=1)".into(),
        )
        .into());
    }
    Ok(())
}
