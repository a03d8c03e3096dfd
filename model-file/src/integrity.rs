//! A SHA-256 seal over an exported model file, so that a damaged file (a flipped
//! byte in a weight, a truncated download) is refused instead of run.
//!
//! A sealed file is an ordinary ONNX file with two extra `metadata_props`
//! entries, placed where protobuf allows any field: the marker
//! `icrl.integrity = sha256-trailer-v1` as the file's first bytes, and
//! `icrl.digest = <64 hex digits>` as its last bytes. The digest is the SHA-256
//! of every byte before the digest entry (the marker, the graph, the weights and
//! all other metadata). Any change to those bytes changes the digest; a change
//! to the digest entry breaks it or makes it disagree; a truncation removes it
//! while the marker at the front still says it must be there. Files from before
//! the seal (no marker, no digest entry) are [`Integrity::Unsealed`], which the
//! runtime loads with a warning.
//!
//! Both entries are written at the byte level, so sealing an older export
//! ([`seal`]) keeps every other byte of it: its weights and graph are unchanged.

/// The marker's metadata key.
pub const MARKER_KEY: &str = "icrl.integrity";
/// The marker's value: the sealing scheme.
pub const SCHEME: &str = "sha256-trailer-v1";
/// The digest's metadata key.
pub const DIGEST_KEY: &str = "icrl.digest";

/// Digits of a SHA-256 digest in hex.
const HEX_LEN: usize = 64;
/// `ModelProto.metadata_props` is field 14, length-delimited: tag `14 << 3 | 2`.
const METADATA_PROPS_TAG: u8 = (14 << 3) | 2;

/// What [`verify`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Integrity {
    /// The file carries a digest and every byte matches it.
    Verified {
        /// The SHA-256, in hex.
        digest: String,
    },
    /// The file carries no seal at all (an export from before sealing).
    Unsealed,
}

/// Why a sealed file is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Damage {
    /// The marker is present but the digest entry is not at the end.
    #[error("it is sealed ({MARKER_KEY}) but its digest entry is missing from the end: the file is truncated or altered")]
    MissingDigest,
    /// The digest entry is present but the marker at the start is not.
    #[error("its seal marker ({MARKER_KEY}) at the start of the file is altered")]
    MissingMarker,
    /// The digest entry holds something other than 64 hex digits.
    #[error("its digest entry ({DIGEST_KEY}) is not 64 hex digits")]
    MalformedDigest,
    /// The bytes do not hash to the recorded digest.
    #[error("its bytes do not match the digest recorded at export (recorded {recorded}, computed {computed}): the file is damaged")]
    Mismatch {
        /// The digest in the file.
        recorded: String,
        /// The digest of the bytes as they are.
        computed: String,
    },
}

fn push_varint(out: &mut Vec<u8>, mut v: usize) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7f) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn push_bytes_field(out: &mut Vec<u8>, tag: u8, bytes: &[u8]) {
    out.push(tag);
    push_varint(out, bytes.len());
    out.extend_from_slice(bytes);
}

/// A top-level `metadata_props` entry, encoded as protobuf.
fn metadata_entry(key: &str, value: &str) -> Vec<u8> {
    let mut inner = Vec::new();
    push_bytes_field(&mut inner, (1 << 3) | 2, key.as_bytes());
    push_bytes_field(&mut inner, (2 << 3) | 2, value.as_bytes());
    let mut out = Vec::new();
    push_bytes_field(&mut out, METADATA_PROPS_TAG, &inner);
    out
}

fn marker() -> Vec<u8> {
    metadata_entry(MARKER_KEY, SCHEME)
}

/// The digest entry's bytes before its 64 digits.
fn digest_prefix() -> Vec<u8> {
    let whole = metadata_entry(DIGEST_KEY, &"0".repeat(HEX_LEN));
    whole[..whole.len() - HEX_LEN].to_vec()
}

fn digest_len() -> usize {
    digest_prefix().len() + HEX_LEN
}

/// The SHA-256 of `bytes`, in lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hmac_sha256::Hash::hash(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Checks the seal of a model file's bytes.
pub fn verify(bytes: &[u8]) -> Result<Integrity, Damage> {
    let marker = marker();
    // A file cut inside the marker is a truncated sealed file too.
    let has_marker = bytes.starts_with(&marker) || (!bytes.is_empty() && marker.starts_with(bytes));
    let n = digest_len();
    let has_digest = bytes.len() >= n && bytes[bytes.len() - n..].starts_with(&digest_prefix());
    match (has_marker, has_digest) {
        (false, false) => Ok(Integrity::Unsealed),
        (true, false) => Err(Damage::MissingDigest),
        (false, true) => Err(Damage::MissingMarker),
        (true, true) => {
            let (body, entry) = bytes.split_at(bytes.len() - n);
            let recorded = &entry[entry.len() - HEX_LEN..];
            if !recorded.iter().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(b)) {
                return Err(Damage::MalformedDigest);
            }
            let recorded =
                String::from_utf8(recorded.to_vec()).map_err(|_| Damage::MalformedDigest)?;
            let computed = sha256_hex(body);
            if computed == recorded {
                Ok(Integrity::Verified { digest: computed })
            } else {
                Err(Damage::Mismatch { recorded, computed })
            }
        }
    }
}

/// Seals a model file's bytes: an unsealed file gains the marker and the
/// digest; a correctly sealed one is returned unchanged; a damaged one is an
/// error (sealing it would bless the damage).
pub fn seal(bytes: &[u8]) -> Result<Vec<u8>, Damage> {
    match verify(bytes)? {
        Integrity::Verified { .. } => Ok(bytes.to_vec()),
        Integrity::Unsealed => {
            let mut out = marker();
            out.extend_from_slice(bytes);
            let digest = sha256_hex(&out);
            out.extend_from_slice(&metadata_entry(DIGEST_KEY, &digest));
            Ok(out)
        }
    }
}

/// The bytes of a correctly sealed file without its seal: the file as it was
/// before [`seal`]. `None` when the file is not sealed or is damaged.
pub fn unsealed_body(bytes: &[u8]) -> Option<&[u8]> {
    match verify(bytes) {
        Ok(Integrity::Verified { .. }) => Some(&bytes[marker().len()..bytes.len() - digest_len()]),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_digest_is_sha256() {
        // FIPS 180-2's examples: "abc" and the empty message.
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(
            sha256_hex(b""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
    }

    /// A stand-in for an ONNX file: any bytes work, the seal never parses them.
    fn body() -> Vec<u8> {
        (0..3000u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect()
    }

    #[test]
    fn a_sealed_file_verifies_and_sealing_is_idempotent() {
        let sealed = seal(&body()).unwrap();
        assert!(matches!(verify(&sealed), Ok(Integrity::Verified { .. })));
        assert_eq!(seal(&sealed).unwrap(), sealed);
        assert_eq!(verify(&body()), Ok(Integrity::Unsealed));
        // The original bytes are kept between the two entries.
        assert_eq!(unsealed_body(&sealed), Some(&body()[..]));
        assert_eq!(unsealed_body(&body()), None);
    }

    #[test]
    fn every_single_byte_flip_and_every_truncation_is_refused() {
        let sealed = seal(&body()).unwrap();
        for i in 0..sealed.len() {
            for bit in [0x01u8, 0x80] {
                let mut m = sealed.clone();
                m[i] ^= bit;
                assert!(verify(&m).is_err(), "flip of bit {bit:#x} at byte {i} accepted");
            }
        }
        for len in 0..sealed.len() {
            // Cutting everything off (len 0) leaves no file to speak of.
            if len == 0 {
                continue;
            }
            assert!(verify(&sealed[..len]).is_err(), "truncation to {len} bytes accepted");
        }
    }

    #[test]
    fn the_entries_are_valid_protobuf_metadata() {
        // tag 0x72, length, then key (0x0a) and value (0x12) strings.
        let m = marker();
        assert_eq!(m[0], 0x72);
        assert_eq!(m[1] as usize, m.len() - 2);
        assert_eq!(m[2], 0x0a);
        assert_eq!(&m[4..4 + MARKER_KEY.len()], MARKER_KEY.as_bytes());
        let mut long = Vec::new();
        push_varint(&mut long, 300);
        assert_eq!(long, [0xac, 0x02]);
    }
}
