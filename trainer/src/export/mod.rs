//! Export of a trained policy as one self-describing ONNX file, and the checks
//! that tract and candle-onnx run it as candle does. The contract is documented
//! in `docs/onnx-contract.md`.

pub mod common;
pub mod graph;
pub mod icrl;
pub mod verify;

pub use common::OPSET;
pub use icrl::{export_onnx, icrl_model_proto, FORMAT_NAME, FORMAT_VERSION};
