//! The CPU kernels behind the training step, each with a
//! hand-written backward checked against candle's composite version:
//! [`fused`] (softmax, layer norm, GELU, linear), [`dense`] (the GEMM calls of
//! linear layers; at the AVX2 level mostly `gemm_avx2`'s packed kernel), [`attention`] (causal self-attention), [`im2col`] and
//! [`trunk`] (the encoder's convolution stack as one op), [`block`] (a decoder
//! block as one op), [`vector_math`] (AVX2 GELU and exponentials) and
//! [`buffers`] (their view of candle's storage). [`crate::ops`] picks the fused
//! or the composite version of each layer.

pub mod attention;
pub mod block;
pub(crate) mod buffers;
pub mod dense;
pub mod fused;
#[cfg(target_arch = "x86_64")]
pub(crate) mod gemm_avx2;
pub mod im2col;
pub mod isa;
#[cfg(test)]
pub(crate) mod testing;
pub mod trunk;
pub mod vector_math;
