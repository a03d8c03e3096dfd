//! Ed25519 signatures over model files: who made a model. The seal
//! ([`icrl_model_file::integrity`]) detects damage, but anyone can re-seal an
//! altered file; a signature made with a secret key says that the holder of
//! that key published exactly these bytes.
//!
//! A signature is a detached file beside the model, `<model>.sig`, so that
//! the model's bytes (and its seal) stay as they are: a JSON object
//! `{"format": "icrl-signature-v1", "key": <public key, 64 hex digits>,
//! "sha256": <the model file's SHA-256, 64 hex>, "signature": <128 hex>}`.
//! The signature is over the bytes `icrl-signature-v1:` followed by the
//! SHA-256 in hex. Keys are 32-byte Ed25519 seeds and public keys written as
//! hex text (`<name>.key`, `<name>.pub`).

use std::path::{Path, PathBuf};

use ed25519_dalek::{Signer, SigningKey, VerifyingKey};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The signature file's format, and the prefix of the signed message.
pub const FORMAT: &str = "icrl-signature-v1";

/// The largest signature or key file read (a few hundred bytes are enough).
const MAX_FILE_BYTES: u64 = 4096;

/// A detached signature of a model file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Signature {
    /// [`FORMAT`].
    pub format: String,
    /// The signer's public key, hex.
    pub key: String,
    /// The signed file's SHA-256, hex.
    pub sha256: String,
    /// The Ed25519 signature, hex.
    pub signature: String,
}

/// Where the signature of `model` lives: `<model>.sig`.
pub fn signature_path(model: &Path) -> PathBuf {
    let mut p = model.as_os_str().to_owned();
    p.push(".sig");
    PathBuf::from(p)
}

/// A new key pair from the operating system's randomness: (secret, public),
/// each as hex text.
pub fn generate() -> Result<(String, String)> {
    let mut seed = [0u8; 32];
    getrandom::getrandom(&mut seed)
        .map_err(|e| Error::BadInput(format!("no randomness for a key: {e}")))?;
    let key = SigningKey::from_bytes(&seed);
    Ok((hex(&seed), hex(key.verifying_key().as_bytes())))
}

/// The signature of a model file's bytes with the secret key `secret` (hex).
pub fn sign(model: &[u8], secret: &str) -> Result<Signature> {
    let key = SigningKey::from_bytes(&unhex::<32>(secret.trim(), "secret key")?);
    let sha256 = icrl_model_file::integrity::sha256_hex(model);
    let sig = key.sign(message(&sha256).as_bytes());
    Ok(Signature {
        format: FORMAT.into(),
        key: hex(key.verifying_key().as_bytes()),
        sha256,
        signature: hex(&sig.to_bytes()),
    })
}

/// Checks that `sig` signs exactly `model`'s bytes under the public key
/// `trusted` (hex); `what` names the model in errors.
pub fn verify(model: &[u8], sig: &Signature, trusted: &str, what: &str) -> Result<()> {
    let refuse = |reason: String| Error::Untrusted { path: what.into(), reason };
    if sig.format != FORMAT {
        return Err(refuse(format!("its signature has format {:?}, not {FORMAT:?}", sig.format)));
    }
    let trusted = trusted.trim();
    let key = VerifyingKey::from_bytes(&unhex::<32>(trusted, "trusted key")?).map_err(|e| {
        Error::BadInput(format!("the trusted key is not an Ed25519 public key: {e}"))
    })?;
    if !sig.key.eq_ignore_ascii_case(trusted) {
        return Err(refuse(format!(
            "it is signed by key {}, not by the trusted key {trusted}",
            sig.key
        )));
    }
    let sha256 = icrl_model_file::integrity::sha256_hex(model);
    if !sig.sha256.eq_ignore_ascii_case(&sha256) {
        return Err(refuse(format!(
            "its bytes (SHA-256 {sha256}) are not those signed ({})",
            sig.sha256
        )));
    }
    let bytes = unhex::<64>(&sig.signature, "signature")
        .map_err(|_| refuse("its signature is not 128 hex digits".into()))?;
    key.verify_strict(message(&sha256).as_bytes(), &ed25519_dalek::Signature::from_bytes(&bytes))
        .map_err(|_| refuse("its signature does not verify under the trusted key".into()))
}

/// Reads the signature beside `model` and verifies the file's bytes against
/// it under `trusted`: the check of `--trusted-key`.
pub fn verify_file(model: &Path, trusted: &str) -> Result<()> {
    let what = model.display().to_string();
    let bytes = std::fs::read(model)
        .map_err(|e| Error::Io { path: what.clone(), reason: e.to_string() })?;
    let sig_path = signature_path(model);
    if !sig_path.exists() {
        return Err(Error::Untrusted {
            path: what,
            reason: format!(
                "it carries no signature ({} is missing; `icrl-run sign` makes one)",
                sig_path.display()
            ),
        });
    }
    let sig = read_signature(&sig_path)?;
    verify(&bytes, &sig, trusted, &what)
}

/// Reads a signature file.
pub fn read_signature(path: &Path) -> Result<Signature> {
    let text = read_small(path)?;
    serde_json::from_str(&text)
        .map_err(|e| Error::BadInput(format!("{}: not a signature file: {e}", path.display())))
}

/// Reads a small text file (a key or a signature), refusing one too large to be either.
pub fn read_small(path: &Path) -> Result<String> {
    let what = path.display().to_string();
    let io = |e: std::io::Error| Error::Io { path: what.clone(), reason: e.to_string() };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() || meta.len() > MAX_FILE_BYTES {
        return Err(Error::BadInput(format!(
            "{what} is not a key or signature file (a file of at most {MAX_FILE_BYTES} bytes)"
        )));
    }
    std::fs::read_to_string(path).map_err(io)
}

fn message(sha256: &str) -> String {
    format!("{FORMAT}:{}", sha256.to_ascii_lowercase())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex<const N: usize>(text: &str, what: &str) -> Result<[u8; N]> {
    let bad = || Error::BadInput(format!("the {what} is not {} hex digits", 2 * N));
    if text.len() != 2 * N || !text.is_ascii() {
        return Err(bad());
    }
    let mut out = [0u8; N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signature_holds_for_its_bytes_and_key_only() {
        let (secret, public) = generate().unwrap();
        let (_, other) = generate().unwrap();
        assert_ne!(public, other);
        let model = b"the bytes of a model".to_vec();
        let sig = sign(&model, &secret).unwrap();
        assert_eq!(sig.key, public);
        verify(&model, &sig, &public, "m").unwrap();
        verify(&model, &sig, &public.to_uppercase(), "m").unwrap();
        let err = |r: Result<()>| r.unwrap_err().to_string();
        // Another key, other bytes, a forged signature, another format.
        assert!(err(verify(&model, &sig, &other, "m")).contains("not by the trusted key"));
        let mut altered = model.clone();
        altered[0] ^= 1;
        assert!(err(verify(&altered, &sig, &public, "m")).contains("are not those signed"));
        let mut forged = sig.clone();
        forged
            .signature
            .replace_range(0..2, if &forged.signature[0..2] == "00" { "01" } else { "00" });
        assert!(err(verify(&model, &forged, &public, "m")).contains("does not verify"));
        let claimed = Signature { key: other.clone(), ..sig.clone() };
        assert!(err(verify(&model, &claimed, &other, "m")).contains("does not verify"));
        let v2 = Signature { format: "v2".into(), ..sig.clone() };
        assert!(err(verify(&model, &v2, &public, "m")).contains("format"));
        // Keys that are not 32 bytes of hex.
        assert!(sign(&model, "abc").is_err());
        assert!(err(verify(&model, &sig, "zz", "m")).contains("not 64 hex digits"));
        // The same key and bytes, the same signature (Ed25519 is deterministic).
        assert_eq!(sign(&model, &secret).unwrap(), sig);
    }

    #[test]
    fn files_beside_the_model() {
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("model.onnx");
        std::fs::write(&model, b"onnx").unwrap();
        assert_eq!(signature_path(&model), dir.path().join("model.onnx.sig"));
        let (secret, public) = generate().unwrap();
        let missing = verify_file(&model, &public).unwrap_err().to_string();
        assert!(missing.contains("carries no signature"), "{missing}");
        let sig = sign(b"onnx", &secret).unwrap();
        std::fs::write(signature_path(&model), serde_json::to_string(&sig).unwrap()).unwrap();
        verify_file(&model, &public).unwrap();
        std::fs::write(signature_path(&model), "{}").unwrap();
        assert!(verify_file(&model, &public)
            .unwrap_err()
            .to_string()
            .contains("not a signature file"));
        let big = dir.path().join("big.sig");
        std::fs::write(&big, vec![b' '; 5000]).unwrap();
        assert!(read_signature(&big).unwrap_err().to_string().contains("at most 4096 bytes"));
    }
}
