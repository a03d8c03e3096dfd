//! The module's exports for `web/icrl.js`: plain `extern "C"` functions over
//! the module's memory, no wasm-bindgen. The page copies bytes in through
//! [`icrl_alloc`], calls a function (0 = success), and reads the answer (JSON
//! on success, the error message on failure) at [`icrl_output_ptr`].

use std::cell::RefCell;
use std::rc::Rc;

use icrl_runtime::{IcrlPolicy, SealRule};

use crate::page_run::{describe, trained_on_attempts, write, WriteRequest};

thread_local! {
    static POLICY: RefCell<Option<Rc<IcrlPolicy>>> = const { RefCell::new(None) };
    // Plays the attempts row: the shipped attempts model, or an opened
    // model that was trained on its own attempts.
    static ATTEMPTS: RefCell<Option<Rc<IcrlPolicy>>> = const { RefCell::new(None) };
    static OUTPUT: RefCell<Vec<u8>> = const { RefCell::new(Vec::new()) };
}

fn answer(result: Result<String, String>) -> i32 {
    let (code, text) = match result {
        Ok(json) => (0, json),
        Err(message) => (1, message),
    };
    OUTPUT.with(|o| *o.borrow_mut() = text.into_bytes());
    code
}

/// `len` bytes the page may fill, freed with [`icrl_free`].
#[no_mangle]
pub extern "C" fn icrl_alloc(len: usize) -> *mut u8 {
    let mut buf = Vec::<u8>::with_capacity(len.max(1));
    let ptr = buf.as_mut_ptr();
    std::mem::forget(buf);
    ptr
}

/// Frees what [`icrl_alloc`] gave.
///
/// # Safety
/// `ptr` and `len` are those of one [`icrl_alloc`] call, not freed before.
#[no_mangle]
pub unsafe extern "C" fn icrl_free(ptr: *mut u8, len: usize) {
    if !ptr.is_null() {
        drop(Vec::from_raw_parts(ptr, 0, len.max(1)));
    }
}

/// The answer of the last call: where it starts.
#[no_mangle]
pub extern "C" fn icrl_output_ptr() -> *const u8 {
    OUTPUT.with(|o| o.borrow().as_ptr())
}

/// The answer of the last call: its length in bytes.
#[no_mangle]
pub extern "C" fn icrl_output_len() -> usize {
    OUTPUT.with(|o| o.borrow().len())
}

/// Installs `policy` for the one- and zero-shot panels; one trained on its
/// own attempts plays the attempts row too (else the shipped attempts model
/// keeps it). Answers `{"model": label, "attempts_model": label}`.
fn install(policy: icrl_runtime::Result<IcrlPolicy>) -> Result<String, String> {
    let policy = Rc::new(policy.map_err(|e| e.to_string())?);
    let label = describe(&policy);
    if trained_on_attempts(&policy) {
        ATTEMPTS.with(|a| *a.borrow_mut() = Some(policy.clone()));
    } else if ATTEMPTS.with(|a| a.borrow().is_none()) {
        let shipped = icrl_runtime::attempts_policy().map_err(|e| e.to_string())?;
        ATTEMPTS.with(|a| *a.borrow_mut() = Some(Rc::new(shipped)));
    }
    POLICY.with(|p| *p.borrow_mut() = Some(policy));
    let attempts = ATTEMPTS.with(|a| a.borrow().as_ref().map(|p| describe(p)));
    Ok(serde_json::json!({ "model": label, "attempts_model": attempts }).to_string())
}

/// Loads the built-in default model (and the shipped attempts model for the
/// attempts row); answers `{"model": label, "attempts_model": label}`.
#[no_mangle]
pub extern "C" fn icrl_load_default() -> i32 {
    ATTEMPTS.with(|a| *a.borrow_mut() = None);
    answer(install(icrl_runtime::default_policy()))
}

/// Loads a model from the `len` bytes at `ptr`. The seal is required: an
/// unsealed or damaged file is refused with the runtime's message, and the
/// model loaded before stays.
///
/// # Safety
/// `ptr` points to `len` bytes the page wrote.
#[no_mangle]
pub unsafe extern "C" fn icrl_load(ptr: *const u8, len: usize) -> i32 {
    let bytes = if len == 0 { &[][..] } else { std::slice::from_raw_parts(ptr, len) };
    answer(install(IcrlPolicy::from_bytes_with(bytes, "the opened file", SealRule::Required)))
}

/// Writes the drawing of the request JSON (`{"strokes": [...], "dynamics":
/// "rotation=..", "seed": N}`) at `ptr`; answers the [`crate::PageRun`] JSON.
///
/// # Safety
/// `ptr` points to `len` bytes the page wrote.
#[no_mangle]
pub unsafe extern "C" fn icrl_write(ptr: *const u8, len: usize) -> i32 {
    let bytes = if len == 0 { &[][..] } else { std::slice::from_raw_parts(ptr, len) };
    answer((|| {
        let request: WriteRequest =
            serde_json::from_slice(bytes).map_err(|e| format!("the request: {e}"))?;
        POLICY.with(|p| {
            ATTEMPTS.with(|a| {
                let (p, a) = (p.borrow(), a.borrow());
                let policy = p.as_ref().ok_or("no model loaded")?;
                let attempts = a.as_ref().ok_or("no attempts model loaded")?;
                let run = write(policy, attempts, &request).map_err(|e| e.to_string())?;
                serde_json::to_string(&run).map_err(|e| e.to_string())
            })
        })
    })())
}

/// One-shot ICRL on a demo file's text (docs/demo-format.md) at `ptr`, as
/// `icrl-run --demo` runs it; answers the same JSON.
///
/// # Safety
/// `ptr` points to `len` bytes the page wrote.
#[no_mangle]
pub unsafe extern "C" fn icrl_run_demo(ptr: *const u8, len: usize) -> i32 {
    let bytes = if len == 0 { &[][..] } else { std::slice::from_raw_parts(ptr, len) };
    answer((|| {
        let text = std::str::from_utf8(bytes).map_err(|e| format!("the demo is not UTF-8: {e}"))?;
        let demo = icrl_env::DemoFile::parse(text, "the demo").map_err(|e| e.to_string())?;
        POLICY.with(|p| {
            let p = p.borrow();
            let policy = p.as_ref().ok_or("no model loaded")?;
            let out = icrl_runtime::run_demo(policy, &demo).map_err(|e| e.to_string())?;
            serde_json::to_string(&out).map_err(|e| e.to_string())
        })
    })())
}

#[cfg(target_arch = "wasm32")]
mod entropy {
    #[link(wasm_import_module = "env")]
    extern "C" {
        /// Fills `len` bytes at `ptr` from crypto.getRandomValues (web/icrl.js).
        fn icrl_fill_random(ptr: *mut u8, len: usize);
    }

    /// getrandom's `custom` backend (0.3 and 0.4 both call this symbol).
    ///
    /// # Safety
    /// `dest` points to `len` writable bytes (getrandom's contract).
    #[no_mangle]
    unsafe extern "Rust" fn __getrandom_v03_custom(
        dest: *mut u8,
        len: usize,
    ) -> Result<(), getrandom::Error> {
        icrl_fill_random(dest, len);
        Ok(())
    }
}
