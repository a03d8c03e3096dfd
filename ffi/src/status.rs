//! Return codes, the last error's message, and the guard that keeps every
//! failure (a panic included) on this side of the boundary as a code.

use std::cell::RefCell;
use std::ffi::{c_char, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Success.
pub const ICRL_OK: i32 = 0;
/// A null pointer, a wrong length or a string that is not UTF-8.
pub const ICRL_ERR_ARGUMENT: i32 = 1;
/// A file that cannot be read.
pub const ICRL_ERR_IO: i32 = 2;
/// A model refused: damaged, unsealed where the seal is required, foreign.
pub const ICRL_ERR_MODEL: i32 = 3;
/// Bad input: a demo file that does not validate, a non-finite observation,
/// a demo whose horizon or image size is not the model's.
pub const ICRL_ERR_INPUT: i32 = 4;
/// Inference failed inside tract.
pub const ICRL_ERR_RUNTIME: i32 = 5;
/// An internal panic, caught before it could cross the boundary.
pub const ICRL_ERR_PANIC: i32 = 6;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// A failure: its code and its message.
pub struct Failure(pub i32, pub String);

impl Failure {
    pub fn argument(message: impl Into<String>) -> Failure {
        Failure(ICRL_ERR_ARGUMENT, message.into())
    }
}

impl From<icrl_runtime::Error> for Failure {
    fn from(e: icrl_runtime::Error) -> Failure {
        use icrl_runtime::Error as E;
        let code = match &e {
            E::Io { .. } => ICRL_ERR_IO,
            E::NotOnnx { .. }
            | E::Foreign { .. }
            | E::Damaged { .. }
            | E::Unsealed { .. }
            | E::Untrusted { .. }
            | E::Model { .. }
            | E::Panicked { .. } => ICRL_ERR_MODEL,
            E::Tract(_) => ICRL_ERR_RUNTIME,
            E::BadInput(_) | E::Env(_) => ICRL_ERR_INPUT,
        };
        Failure(code, e.to_string())
    }
}

impl From<icrl_env::Error> for Failure {
    fn from(e: icrl_env::Error) -> Failure {
        let code = match &e {
            icrl_env::Error::Io { .. } => ICRL_ERR_IO,
            icrl_env::Error::Policy(_) => ICRL_ERR_RUNTIME,
            _ => ICRL_ERR_INPUT,
        };
        Failure(code, e.to_string())
    }
}

fn set_last_error(message: &str) {
    // A message with a NUL byte would be cut there by C: drop the NULs.
    let text = CString::new(message.replace('\0', "")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = text);
}

/// Runs `body`, turning its failure or panic into a code and the thread's
/// last error.
pub fn guard(body: impl FnOnce() -> Result<(), Failure>) -> i32 {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => {
            set_last_error("");
            ICRL_OK
        }
        Ok(Err(Failure(code, message))) => {
            set_last_error(&message);
            code
        }
        Err(payload) => {
            let what = icrl_runtime::guard::panic_message(payload.as_ref());
            set_last_error(&format!("internal panic (a bug; please report it): {what}"));
            ICRL_ERR_PANIC
        }
    }
}

/// The message of this thread's last failure ("" after a success). Valid
/// until the thread's next call into the library; never null.
#[no_mangle]
pub extern "C" fn icrl_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}
