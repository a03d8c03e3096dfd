//! What one fuzz case ends in ([`Outcome`], refused by which [`Cause`]),
//! the wrapper that turns an escaped panic into an outcome, and the byte
//! edits every target's mutants start from: the leaf the harness's targets
//! share.

use std::panic::{catch_unwind, AssertUnwindSafe};

use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// How one case ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// The input was accepted (and, where it applies, run).
    Accepted,
    /// The input was refused with an error message, for this cause.
    Refused(Cause),
    /// A panic inside a dependency (tract), caught at the runtime's boundary
    /// and reported as an error naming the file and stage: a refusal.
    CaughtPanic,
    /// A panic escaped the entry point: a bug.
    Panicked(String),
    /// A damaged sealed model loaded: a bug.
    DamageAccepted,
    /// A promise broken without a panic (a cut line kept, an unbounded file
    /// read, a damaged checkpoint verified, two writers at once): a bug.
    Broken(String),
}

/// Who refused an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Cause {
    /// The integrity seal, before tract saw the file.
    Seal,
    /// The ONNX parser or tract (loading or planning the graph).
    Tract,
    /// The project's own checks: a file of the wrong kind, a value out of
    /// range, a parse error in a demo, config, sweep or drawing.
    Validation,
}

impl Outcome {
    /// True for the outcomes that fail the fuzz run.
    pub fn is_failure(&self) -> bool {
        matches!(self, Outcome::Panicked(_) | Outcome::DamageAccepted | Outcome::Broken(_))
    }
}

/// Runs `f`, reporting an escaped panic as [`Outcome::Panicked`].
pub fn contained(f: impl FnOnce() -> Outcome) -> Outcome {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let msg = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Outcome::Panicked(msg)
    })
}

/// Byte-level damage: flips, overwrites, deletions, insertions, truncation.
pub fn mutate_bytes(bytes: &mut Vec<u8>, rng: &mut ChaCha8Rng) {
    let edits = 1 + rng.gen_range(0..3);
    for _ in 0..edits {
        let n = bytes.len();
        match rng.gen_range(0..7) {
            _ if n == 0 => bytes.push(rng.gen()),
            0 => {
                let i = rng.gen_range(0..n);
                bytes[i] ^= 1 << rng.gen_range(0..8);
            }
            1 => {
                let i = rng.gen_range(0..n);
                bytes[i] = *[0u8, 0xff, 0x7f, 0x80, b'9', b'-', b'"', b'\n']
                    .choose(rng)
                    .expect("non-empty");
            }
            2 => {
                let i = rng.gen_range(0..n);
                let len = rng.gen_range(1..=(n - i).min(64));
                bytes.drain(i..i + len);
            }
            3 => {
                let i = rng.gen_range(0..=n);
                let extra: Vec<u8> = (0..rng.gen_range(1..16)).map(|_| rng.gen()).collect();
                bytes.splice(i..i, extra);
            }
            4 => bytes.truncate(rng.gen_range(0..n)),
            5 => {
                let i = rng.gen_range(0..n);
                let len = rng.gen_range(1..=(n - i).min(32));
                let chunk = bytes[i..i + len].to_vec();
                let j = rng.gen_range(0..=bytes.len());
                bytes.splice(j..j, chunk);
            }
            _ => {
                // A flip inside a float: sign, exponent or mantissa of a weight.
                let i = rng.gen_range(0..n);
                bytes[i] = bytes[i].wrapping_add(rng.gen_range(1..=255));
            }
        }
    }
}
