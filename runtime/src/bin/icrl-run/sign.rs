//! `icrl-run keygen` and `icrl-run sign`: Ed25519 keys and detached
//! signatures of model files (icrl_runtime::signature), which
//! `--trusted-key` then requires.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use icrl_env::shared::io::write_atomic;

/// The arguments of `icrl-run keygen`.
#[derive(Args)]
pub struct KeygenArgs {
    /// Write the secret key to NAME.key (readable by its owner only) and
    /// the public key to NAME.pub.
    #[arg(long, value_name = "NAME")]
    out: PathBuf,
    /// Replace existing key files (otherwise refused: a lost secret key
    /// cannot be recovered).
    #[arg(long)]
    force: bool,
}

/// The arguments of `icrl-run sign`.
#[derive(Args)]
pub struct SignArgs {
    /// The secret key file (from `icrl-run keygen`).
    #[arg(long)]
    key: PathBuf,
    /// The model files to sign: each gets MODEL.sig beside it.
    #[arg(required = true)]
    models: Vec<PathBuf>,
    /// Replace existing signature files.
    #[arg(long)]
    force: bool,
}

fn with_extension(name: &Path, ext: &str) -> PathBuf {
    let mut p = name.as_os_str().to_owned();
    p.push(ext);
    PathBuf::from(p)
}

fn refuse_existing(path: &Path, force: bool) -> Result<()> {
    if path.exists() && !force {
        return Err(icrl_runtime::Error::BadInput(format!(
            "{} exists: pass --force to replace it",
            path.display()
        ))
        .into());
    }
    Ok(())
}

/// Runs `icrl-run keygen`.
pub fn keygen(args: KeygenArgs) -> Result<()> {
    let (secret_path, public_path) =
        (with_extension(&args.out, ".key"), with_extension(&args.out, ".pub"));
    refuse_existing(&secret_path, args.force)?;
    refuse_existing(&public_path, args.force)?;
    let (secret, public) = icrl_runtime::signature::generate()?;
    write_atomic(&secret_path, format!("{secret}\n").as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&secret_path, std::fs::Permissions::from_mode(0o600))?;
    }
    write_atomic(&public_path, format!("{public}\n").as_bytes())?;
    println!(
        "{}",
        serde_json::json!({"secret_key": secret_path, "public_key": public_path, "key": public})
    );
    Ok(())
}

/// Runs `icrl-run sign`.
pub fn sign(args: SignArgs) -> Result<()> {
    let secret = icrl_runtime::signature::read_small(&args.key)?;
    for model in &args.models {
        let out = icrl_runtime::signature::signature_path(model);
        refuse_existing(&out, args.force)?;
        let bytes =
            icrl_env::shared::io::read_bounded(model, icrl_env::shared::io::FileKind::Model)
                .map_err(|e| icrl_runtime::Error::Io {
                    path: model.display().to_string(),
                    reason: e.to_string(),
                })?;
        let sig = icrl_runtime::signature::sign(&bytes, &secret)?;
        write_atomic(&out, format!("{}\n", serde_json::to_string_pretty(&sig)?).as_bytes())?;
        println!(
            "{}",
            serde_json::json!({"model": model, "signature": out, "key": sig.key, "sha256": sig.sha256})
        );
    }
    Ok(())
}
