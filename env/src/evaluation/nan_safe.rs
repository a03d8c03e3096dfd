//! Comparisons of outputs that cannot be fooled by NaN: `f32::max` returns
//! its other operand when one is NaN, so a fold of differences with it reads
//! a NaN output as zero error. Here a non-finite value on either side, or a
//! length mismatch, makes the error infinite, so every `error < tolerance`
//! check fails on it. The gate's data-set replay, the exporter's check and the
//! tests use these.

/// The largest `|a_i - b_i|`; infinite when a value on either side is NaN or
/// infinite, or when the lengths differ.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    let mut worst = 0f64;
    for (&x, &y) in a.iter().zip(b) {
        if !(x.is_finite() && y.is_finite()) {
            return f64::INFINITY;
        }
        let d = (x as f64 - y as f64).abs();
        if d > worst {
            worst = d;
        }
    }
    worst
}

/// `max |a - b| / max(max |b|, 1e-6)`: the error relative to the reference's
/// scale; infinite as [`max_abs_diff`] is.
pub fn relative_error(a: &[f32], b: &[f32]) -> f64 {
    let diff = max_abs_diff(a, b);
    if !diff.is_finite() {
        return diff;
    }
    let scale = b.iter().map(|v| v.abs() as f64).fold(1e-6f64, |m, v| if v > m { v } else { m });
    diff / scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_infinity_and_length_mismatch_are_infinite_errors() {
        assert_eq!(max_abs_diff(&[1.0, 2.0], &[1.0, 2.5]), 0.5);
        assert_eq!(max_abs_diff(&[], &[]), 0.0);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert_eq!(max_abs_diff(&[1.0, bad], &[1.0, 2.0]), f64::INFINITY);
            assert_eq!(max_abs_diff(&[1.0, 2.0], &[bad, 2.0]), f64::INFINITY);
            assert_eq!(relative_error(&[bad], &[1.0]), f64::INFINITY);
            assert!(!(relative_error(&[bad], &[1.0]) < 1e-4), "a tolerance check fails");
        }
        assert_eq!(max_abs_diff(&[1.0], &[1.0, 2.0]), f64::INFINITY);
        assert!((relative_error(&[2.0, 4.2], &[2.0, 4.0]) - 0.05).abs() < 1e-6);
        assert!((relative_error(&[1e-7], &[0.0]) - 0.1).abs() < 1e-6, "scale floor 1e-6");
    }
}
