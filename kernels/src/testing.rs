//! Shared by the property tests of the fused ops: compare a fused op with
//! its composite candle version.

use std::cell::RefCell;

use candle_core::{Device, Shape, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

thread_local! {
    /// The test data's generator: reseeded by every property-test case
    /// from its `seed` input, so a failing case replays with its data.
    static RNG: RefCell<ChaCha8Rng> = RefCell::new(ChaCha8Rng::seed_from_u64(0));
}

/// Restarts this thread's test-data generator at `seed`.
pub fn reseed(seed: u64) {
    RNG.with(|r| *r.borrow_mut() = ChaCha8Rng::seed_from_u64(seed));
}

/// Normal samples `N(mean, std^2)` of `shape` from the seeded generator
/// (in place of candle's unseeded `Tensor::randn`).
pub fn randn(mean: f32, std: f32, shape: impl Into<Shape>) -> Tensor {
    let shape = shape.into();
    let normal = Normal::new(mean, std).expect("a finite, non-negative std");
    let data: Vec<f32> = RNG.with(|r| {
        let mut r = r.borrow_mut();
        (0..shape.elem_count()).map(|_| normal.sample(&mut *r)).collect()
    });
    Tensor::from_vec(data, shape, &Device::Cpu).expect("the shape holds the data")
}

/// [`randn`] in f64.
pub fn randn_f64(mean: f64, std: f64, shape: impl Into<Shape>) -> Tensor {
    randn(mean as f32, std as f32, shape).to_dtype(candle_core::DType::F64).expect("f64")
}

/// Largest absolute difference relative to the largest magnitude of `b`.
pub fn rel(a: &Tensor, b: &Tensor) -> f64 {
    let d: f32 =
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap();
    let s: f32 = b.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap();
    d as f64 / (s as f64).max(1e-6)
}

/// Forward and every gradient of `fused` and `composite` on the same
/// inputs and the same random upstream gradient agree within 1e-4.
pub fn check(
    inputs: &[Var],
    fused: impl Fn(&[Tensor]) -> Tensor,
    composite: impl Fn(&[Tensor]) -> Tensor,
) {
    let ts: Vec<Tensor> = inputs.iter().map(|v| v.as_tensor().clone()).collect();
    let (yf, yc) = (fused(&ts), composite(&ts));
    assert!(rel(&yf, &yc) < 1e-4, "forward differs by {}", rel(&yf, &yc));
    let up = randn(0.0, 1.0, yc.shape());
    let gf = (yf * &up).unwrap().sum_all().unwrap().backward().unwrap();
    let gc = (yc * &up).unwrap().sum_all().unwrap().backward().unwrap();
    for (i, v) in inputs.iter().enumerate() {
        let (a, b) = (
            gf.get(v.as_tensor()).expect("fused gradient"),
            gc.get(v.as_tensor()).expect("composite gradient"),
        );
        let e = rel(a, b);
        assert!(e < 1e-4, "gradient of input {i} differs by {e:.2e}");
    }
}

pub fn var(shape: &[usize], scale: f32) -> Var {
    Var::from_tensor(&(randn(0.0, 1.0, shape) * scale as f64).unwrap()).unwrap()
}
