//! The boundary between the runtime and tract: a panic inside tract (a damaged
//! or foreign model can reach an `unwrap` in its analysis) becomes an
//! [`Error::Panicked`] naming the file and the stage, never a crash.

use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Once;

pub use crate::error::Stage;
use crate::error::{Error, Result};

thread_local! {
    /// True while this thread is inside [`guarded`].
    static GUARDED: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f`, turning a panic into [`Error::Panicked`] for `file` at `stage`.
pub(crate) fn guarded<T>(file: &str, stage: Stage, f: impl FnOnce() -> Result<T>) -> Result<T> {
    let outer = GUARDED.with(|g| g.replace(true));
    let result = catch_unwind(AssertUnwindSafe(f));
    GUARDED.with(|g| g.set(outer));
    result.unwrap_or_else(|payload| {
        let message = panic_message(payload.as_ref());
        Err(Error::Panicked { path: file.to_string(), stage, message })
    })
}

/// The message a caught panic carries (`panic!("...")` gives a `&str` or a
/// `String`); for the boundaries that report panics as errors (this one,
/// Python's, C's).
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Keeps the panic hook from printing the panics the runtime catches and
/// reports as errors (every other panic prints as before). For programs that
/// report errors themselves, such as the CLIs; call it once at start.
pub fn silence_caught_panics() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !GUARDED.with(|g| g.get()) {
                previous(info);
            }
        }));
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_an_error_naming_the_file_and_stage() {
        silence_caught_panics();
        let e = guarded::<()>("m.onnx", Stage::Plan, || panic!("boom {}", 7)).unwrap_err();
        assert_eq!(e.to_string(), "m.onnx: tract panicked while planning: boom 7");
        assert_eq!(guarded("m.onnx", Stage::Run, || Ok(3)).unwrap(), 3);
        assert!(!GUARDED.with(|g| g.get()), "the flag is reset after a panic");
    }
}
