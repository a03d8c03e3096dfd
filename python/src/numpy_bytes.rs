//! Arrays handed to numpy as byte arrays: one copy of the values into the
//! Python object, which `np.frombuffer` then reads without another.

use pyo3::prelude::*;
use pyo3::types::PyByteArray;

/// Five arrays' bytes, as a batch of the vector environment (goal images,
/// step tokens, rewards, terminated, truncated) or of the training data
/// (images, steps, targets, mask, dynamics) crosses.
pub type FiveArrays<'py> = (
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
);

/// `v` as the bytes of a float32 array.
pub fn f32_bytes<'py>(py: Python<'py>, v: &[f32]) -> Bound<'py, PyByteArray> {
    PyByteArray::new(py, bytemuck::cast_slice(v))
}
