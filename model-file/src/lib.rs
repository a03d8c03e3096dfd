//! # icrl-model-file
//!
//! The exported model file's format, shared by the trainer (which writes it)
//! and the runtime (which reads it), the C library, the web page and the
//! Python package through the runtime: the ONNX contract (graph names,
//! metadata keys, the token layout; [`contract`]) and the SHA-256 seal over
//! the file's bytes ([`integrity`]). The environment itself uses neither.
#![warn(missing_docs)]

pub mod contract;
pub mod integrity;
