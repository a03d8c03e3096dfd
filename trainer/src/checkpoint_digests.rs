//! The digests of a checkpoint's files (`digests.json`), written last and
//! verified on resume. A flipped bit in the weights would otherwise be
//! resumed from and sealed into the next `model.onnx`, the damage then
//! inside a valid seal; a truncated optimizer state would fail deep in the
//! tensor reader without naming its file.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::{Error, Result};

/// The digest file's name inside a checkpoint folder.
pub const FILE: &str = "digests.json";

/// The files a checkpoint's digests cover.
pub const COVERED: [&str; 4] =
    ["weights.safetensors", "optimizer.safetensors", "state.json", "model.onnx"];

fn file_err(path: &Path, reason: impl std::fmt::Display) -> Error {
    Error::File { path: path.display().to_string(), reason: reason.to_string() }
}

fn sha256_of(path: &Path) -> Result<String> {
    let bytes = icrl_env::shared::io::read_bounded(path, icrl_env::shared::io::FileKind::Model)
        .map_err(|e| file_err(path, e))?;
    Ok(hmac_sha256::Hash::hash(&bytes).iter().map(|b| format!("{b:02x}")).collect())
}

/// Records the SHA-256 of every covered file of the checkpoint in `dir`
/// (all of them must exist), atomically.
pub fn write(dir: &Path) -> Result<()> {
    let digests = COVERED
        .iter()
        .map(|name| Ok((name.to_string(), sha256_of(&dir.join(name))?)))
        .collect::<Result<BTreeMap<String, String>>>()?;
    let text = serde_json::to_string_pretty(&digests).expect("digests serialise");
    icrl_env::shared::io::write_atomic(dir.join(FILE), text.as_bytes())?;
    Ok(())
}

/// What [`verify`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verified {
    /// Every covered file matches its recorded digest.
    Intact,
    /// The checkpoint has no digests (written before they were recorded).
    Unrecorded,
}

/// Checks every covered file of the checkpoint in `dir` against its
/// recorded digest: a missing, damaged or unlisted file is an error naming
/// it.
pub fn verify(dir: &Path) -> Result<Verified> {
    let path = dir.join(FILE);
    if !path.exists() {
        return Ok(Verified::Unrecorded);
    }
    let text = icrl_env::shared::io::read_text_bounded(&path, icrl_env::shared::io::FileKind::Json)
        .map_err(|e| file_err(&path, e))?;
    let digests: BTreeMap<String, String> = serde_json::from_str(&text)
        .map_err(|e| file_err(&path, format!("not a digest file ({e})")))?;
    for name in COVERED {
        let file = dir.join(name);
        let Some(recorded) = digests.get(name) else {
            return Err(file_err(&path, format!("lists no digest of {name}")));
        };
        if !file.exists() {
            return Err(file_err(&file, "missing from its checkpoint"));
        }
        let now = sha256_of(&file)?;
        if &now != recorded {
            return Err(file_err(
                &file,
                format!(
                    "damaged: its SHA-256 is {now}, the checkpoint recorded {recorded}; resume from an earlier checkpoint (point latest.json at it) or start afresh with --force"
                ),
            ));
        }
    }
    Ok(Verified::Intact)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checkpoint() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        for (i, name) in COVERED.iter().enumerate() {
            std::fs::write(dir.path().join(name), vec![i as u8; 64]).unwrap();
        }
        dir
    }

    #[test]
    fn a_flipped_bit_a_cut_file_or_a_missing_one_is_named() {
        let dir = checkpoint();
        assert_eq!(verify(dir.path()).unwrap(), Verified::Unrecorded);
        write(dir.path()).unwrap();
        assert_eq!(verify(dir.path()).unwrap(), Verified::Intact);
        let weights = dir.path().join("weights.safetensors");
        let mut bytes = std::fs::read(&weights).unwrap();
        bytes[10] ^= 1;
        std::fs::write(&weights, &bytes).unwrap();
        let e = verify(dir.path()).unwrap_err().to_string();
        assert!(e.contains("weights.safetensors") && e.contains("damaged"), "{e}");
        bytes[10] ^= 1;
        std::fs::write(&weights, &bytes).unwrap();
        let optimizer = dir.path().join("optimizer.safetensors");
        std::fs::write(&optimizer, &std::fs::read(&optimizer).unwrap()[..10]).unwrap();
        let e = verify(dir.path()).unwrap_err().to_string();
        assert!(e.contains("optimizer.safetensors") && e.contains("damaged"), "{e}");
        std::fs::remove_file(&optimizer).unwrap();
        let e = verify(dir.path()).unwrap_err().to_string();
        assert!(e.contains("optimizer.safetensors") && e.contains("missing"), "{e}");
        std::fs::write(dir.path().join(FILE), "{").unwrap();
        assert!(verify(dir.path()).unwrap_err().to_string().contains("not a digest file"));
    }
}
