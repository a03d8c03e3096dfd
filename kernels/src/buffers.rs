//! The kernels' view of candle's storage: a contiguous f32 slice, or an error
//! naming the op that needed it.

use candle_core::{CpuStorage, Layout, Result};

/// The f32 data of a contiguous tensor (`what` names the op in errors).
pub(crate) fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let CpuStorage::F32(v) = s else { candle_core::bail!("{what}: only f32 is supported") };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("{what}: the input must be contiguous"),
    }
}
