//! Reading the caller's pointers: every one is checked for null (and strings
//! for UTF-8) before it is read.

use std::ffi::{c_char, CStr};

use crate::status::Failure;

/// A NUL-terminated UTF-8 string.
///
/// # Safety
/// `p` is null or points to a NUL-terminated string that outlives the call.
pub unsafe fn text<'a>(p: *const c_char, what: &str) -> Result<&'a str, Failure> {
    if p.is_null() {
        return Err(Failure::argument(format!("{what} is null")));
    }
    CStr::from_ptr(p).to_str().map_err(|_| Failure::argument(format!("{what} is not UTF-8")))
}

/// `len` values at `p` (an empty slice for `len == 0`, whatever `p`).
///
/// # Safety
/// `p` is null or points to `len` readable values.
pub unsafe fn slice<'a, T>(p: *const T, len: usize, what: &str) -> Result<&'a [T], Failure> {
    if len == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(Failure::argument(format!("{what} is null")));
    }
    Ok(std::slice::from_raw_parts(p, len))
}

/// `len` writable values at `p`.
///
/// # Safety
/// `p` is null or points to `len` writable values.
pub unsafe fn slice_mut<'a, T>(p: *mut T, len: usize, what: &str) -> Result<&'a mut [T], Failure> {
    if p.is_null() {
        return Err(Failure::argument(format!("{what} is null")));
    }
    Ok(std::slice::from_raw_parts_mut(p, len))
}

/// The object behind a handle.
///
/// # Safety
/// `p` is null or a live handle of this type made by the library.
pub unsafe fn handle<'a, T>(p: *const T, what: &str) -> Result<&'a T, Failure> {
    p.as_ref().ok_or_else(|| Failure::argument(format!("{what} is null")))
}

/// The object behind a handle, mutably.
///
/// # Safety
/// `p` is null or a live handle of this type made by the library, used by
/// one thread at a time.
pub unsafe fn handle_mut<'a, T>(p: *mut T, what: &str) -> Result<&'a mut T, Failure> {
    p.as_mut().ok_or_else(|| Failure::argument(format!("{what} is null")))
}

/// Hands `value` to the caller through `out`.
///
/// # Safety
/// `out` is null or writable.
pub unsafe fn give<T>(out: *mut *mut T, value: T) -> Result<(), Failure> {
    if out.is_null() {
        return Err(Failure::argument("the output pointer is null"));
    }
    *out = Box::into_raw(Box::new(value));
    Ok(())
}
