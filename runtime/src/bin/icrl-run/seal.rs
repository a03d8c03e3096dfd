//! `icrl-run seal`: adds the integrity seal to exports made before sealing,
//! after they replay their backend-test data sets.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use icrl_env::shared::io::{read_bounded, FileKind};
use icrl_runtime::SealRule;

use crate::load::load_any;

/// The arguments of `icrl-run seal`.
#[derive(Args)]
pub struct SealArgs {
    /// The policies (.onnx).
    #[arg(required = true)]
    models: Vec<PathBuf>,
    /// Seal a file that has no backend-test data set beside it, checked
    /// only by loading it (a damaged file that still loads gets sealed).
    #[arg(long)]
    without_data_set: bool,
}

/// Runs `icrl-run seal`.
pub fn run(args: SealArgs) -> Result<()> {
    let SealArgs { models, without_data_set } = args;
    seal_files(&models, without_data_set)
}

/// Seals each file that loads and reproduces its backend-test data sets.
fn seal_files(models: &[PathBuf], without_data_set: bool) -> Result<()> {
    use icrl_runtime::report::check::{data_sets, DATA_SET_TOLERANCE};
    for path in models {
        let name = path.display().to_string();
        let bytes = read_bounded(path, FileKind::Model)
            .map_err(|e| icrl_runtime::Error::Io { path: name.clone(), reason: e.to_string() })?;
        let sealed = icrl_model_file::integrity::seal(&bytes).map_err(|d| {
            icrl_runtime::Error::Damaged { path: name.clone(), reason: d.to_string() }
        })?;
        // Only a file that loads as a policy is sealed: sealing must not bless a broken one.
        let (info, _) = load_any(&sealed, &name, SealRule::Required)?;
        if sealed == bytes {
            eprintln!("{name} is already sealed (sha256 {})", info.digest.unwrap_or_default());
            continue;
        }
        // Loading is not enough: a damaged weight still loads. The file must
        // also compute what it computed when it was exported.
        let folder = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let sets = data_sets(&folder)?;
        if sets.is_empty() && !without_data_set {
            return Err(icrl_runtime::Error::BadInput(format!(
                "{name}: no backend-test data set (test_data_set_*/) beside it, so nothing shows \
                 that it is undamaged; --without-data-set seals it after loading it only"
            ))
            .into());
        }
        for set in &sets {
            let err = icrl_runtime::data_set_replay::replay_data_set(path, set)?;
            if !(err <= DATA_SET_TOLERANCE) {
                return Err(icrl_runtime::Error::BadInput(format!(
                    "{name} is not sealed: it replays {} with relative error {err:e}, over \
                     {DATA_SET_TOLERANCE:e}, so it no longer computes what was exported",
                    set.display()
                ))
                .into());
            }
        }
        icrl_env::shared::io::write_atomic(path, &sealed)?;
        eprintln!(
            "sealed {name} (sha256 {}; {} data set(s) replayed)",
            info.digest.unwrap_or_default(),
            sets.len()
        );
    }
    Ok(())
}
