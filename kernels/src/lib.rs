//! # icrl-kernels
//!
//! The CPU kernels behind the ICRL trainer's training step, each a candle
//! op with a hand-written backward checked against candle's composite
//! version by property tests: [`fused`] (softmax, layer norm, GELU, linear),
//! [`dense`] (the GEMM calls of linear layers; at the AVX2 level mostly
//! `gemm_avx2`'s packed kernel), [`attention`] (causal self-attention),
//! [`im2col`] and [`trunk`] (the encoder's convolution stack as one op),
//! [`block`] (a decoder block as one op), [`decode_attention`] (one new
//! token over a cache, for the trainer's closed loops), [`vector_math`] (AVX2 and AVX-512
//! GELU and exponentials), [`isa`] (which instruction set runs) and
//! `buffers` (their view of candle's storage). The trainer's `ops` picks the
//! fused or the composite version of each layer.
//!
//! Every `unsafe` block of the trainer's step is here, and this crate alone
//! builds without overflow checks (the workspace's Cargo.toml).

pub mod attention;
pub mod block;
pub(crate) mod buffers;
pub mod decode_attention;
pub mod dense;
pub mod fused;
#[cfg(target_arch = "x86_64")]
pub(crate) mod gemm_avx2;
pub mod im2col;
pub mod isa;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
pub mod trunk;
pub mod vector_math;
