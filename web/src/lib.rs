//! # icrl-web: draw a character, watch the policy write it
//!
//! The runtime compiled to WebAssembly for `web/index.html`. [`write`] does
//! the page's work natively too (the tests compare the two): it builds the
//! demonstration from the user's strokes exactly as `icrl-env demo --strokes`
//! does, lets the policy write the query one-shot after it and zero-shot
//! without it, and returns everything the page draws as JSON.
//!
//! The wasm exports ([`wasm_api`]) are plain `extern "C"` functions over the
//! module's memory; `web/icrl.js` is their hand-written loader.

pub mod page_run;
pub mod wasm_api;

pub use page_run::{write, PageRun, WriteRequest};
