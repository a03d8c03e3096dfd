//! The MAML policy's MLP as a pure function of its weights, with its gradient
//! written out by hand.
//!
//! The inner loop of MAML needs the gradient of the support loss as a tensor
//! expression of the weights, so that the outer loss can be differentiated
//! through it (second-order MAML). candle's autograd cannot provide that:
//! `Tensor::backward` detaches the gradient flowing into every node
//! (candle-core 0.11, `backprop.rs`; only the undocumented
//! `CANDLE_GRAD_DO_NOT_DETACH` variable turns that off, for the whole
//! process), so differentiating one of its gradients again silently keeps only
//! the local factors and gives wrong second derivatives (tested below). So
//! [`loss_and_grad`] computes the
//! MSE gradient of the MLP from ordinary tensor operations, and candle's
//! autograd then differentiates through it exactly. The same operations are
//! what the exported ONNX adaptation step runs (`maml::export`).
//!
//! # Shapes
//! Weights come as `[W_0, b_0, W_1, b_1, ..]` with `W_l: (T, in, out)` and
//! `b_l: (T, 1, out)`, one set per task `T` (a meta-batch adapts each task's own
//! copy); inputs `x: (T, R, D)`, targets `y: (T, R, 3)`.

use candle_core::{Result, Tensor};

/// The MLP's output and what its backward pass needs.
pub struct Forward {
    /// `(T, R, out)`.
    pub out: Tensor,
    /// The input of each layer, `(T, R, in_l)`.
    inputs: Vec<Tensor>,
    /// The pre-activation of each hidden layer, `(T, R, out_l)`.
    pre: Vec<Tensor>,
}

/// Runs the MLP: `h_{l+1} = relu(h_l W_l + b_l)`, no ReLU after the last layer.
pub fn forward(weights: &[Tensor], x: &Tensor) -> Result<Forward> {
    let layers = weights.len() / 2;
    let mut h = x.clone();
    let (mut inputs, mut pre) = (Vec::with_capacity(layers), Vec::with_capacity(layers));
    for l in 0..layers {
        let z = h.matmul(&weights[2 * l])?.broadcast_add(&weights[2 * l + 1])?;
        inputs.push(h);
        if l + 1 == layers {
            return Ok(Forward { out: z, inputs, pre });
        }
        h = z.relu()?;
        pre.push(z);
    }
    candle_core::bail!("an MLP needs at least one layer")
}

/// Per-task MSE `(T)`: the mean over rows and action dimensions.
pub fn mse(out: &Tensor, y: &Tensor) -> Result<Tensor> {
    let n = (out.dim(1)? * out.dim(2)?) as f64;
    (out - y)?.sqr()?.sum((1, 2))? / n
}

/// The per-task MSE `(T)` and its gradient with respect to every weight (same
/// layout as `weights`), built from differentiable tensor operations.
pub fn loss_and_grad(weights: &[Tensor], x: &Tensor, y: &Tensor) -> Result<(Tensor, Vec<Tensor>)> {
    let f = forward(weights, x)?;
    let n = (f.out.dim(1)? * f.out.dim(2)?) as f64;
    let diff = (&f.out - y)?;
    let loss = (diff.sqr()?.sum((1, 2))? / n)?;
    let layers = weights.len() / 2;
    let mut grads = vec![None; weights.len()];
    let mut d = (diff * (2.0 / n))?; // dL/dz of the last layer, (T, R, out)
    for l in (0..layers).rev() {
        grads[2 * l] = Some(f.inputs[l].transpose(1, 2)?.matmul(&d)?); // (T, in, out)
        grads[2 * l + 1] = Some(d.sum_keepdim(1)?); // (T, 1, out)
        if l > 0 {
            let dh = d.matmul(&weights[2 * l].transpose(1, 2)?)?; // (T, R, in)
            let active = f.pre[l - 1].gt(0f32)?.to_dtype(dh.dtype())?;
            d = (dh * active)?;
        }
    }
    Ok((loss, grads.into_iter().map(|g| g.expect("every layer visited")).collect()))
}

/// One inner step `w - lr * grad` per weight; `lr` is a scalar tensor (rank 0)
/// so that a learned step size receives its gradient. With `first_order`, the
/// gradient is a constant for the outer loop (FOMAML).
pub fn inner_step(
    weights: &[Tensor],
    x: &Tensor,
    y: &Tensor,
    lr: &Tensor,
    first_order: bool,
) -> Result<(Tensor, Vec<Tensor>)> {
    let (loss, grads) = loss_and_grad(weights, x, y)?;
    let next = weights
        .iter()
        .zip(grads)
        .map(|(w, g)| {
            let g = if first_order { g.detach() } else { g };
            w - g.broadcast_mul(lr)?
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((loss, next))
}

/// `steps` inner steps; returns the adapted weights and the support loss
/// before each step.
pub fn adapt(
    weights: &[Tensor],
    x: &Tensor,
    y: &Tensor,
    lr: &Tensor,
    steps: usize,
    first_order: bool,
) -> Result<(Vec<Tensor>, Vec<Tensor>)> {
    let mut w = weights.to_vec();
    let mut losses = Vec::with_capacity(steps);
    for _ in 0..steps {
        let (loss, next) = inner_step(&w, x, y, lr, first_order)?;
        losses.push(loss);
        w = next;
    }
    Ok((w, losses))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};

    fn weights(dims: &[usize], t: usize, dtype: DType) -> Vec<Var> {
        dims.windows(2)
            .flat_map(|p| {
                let w = Var::from_tensor(
                    &(crate::kernels::testing::randn(0.0, 1.0, (t, p[0], p[1]))
                        / (p[0] as f64).sqrt())
                    .unwrap()
                    .to_dtype(dtype)
                    .unwrap(),
                )
                .unwrap();
                let b = Var::from_tensor(
                    &(crate::kernels::testing::randn(0.0, 0.1, (t, 1, p[1])))
                        .to_dtype(dtype)
                        .unwrap(),
                )
                .unwrap();
                [w, b]
            })
            .collect()
    }

    fn max_rel(a: &Tensor, b: &Tensor) -> f64 {
        let d = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap();
        let s = b
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
            .max(1e-6);
        d / s
    }

    #[test]
    fn candle_backward_gives_wrong_second_derivatives() {
        // The finding behind this module: `backward` detaches the gradient
        // flowing into every node, so differentiating a gradient again keeps
        // only the local factors. For y = sum(x^4), dy/dx = 4 x^3 and the true
        // second derivative is 12 x^2; candle's autograd of its own gradient
        // silently gives 4 x^2 (the path through the upstream 2u is cut).
        let x = Var::new(&[1.5f32, -0.5], &Device::Cpu).unwrap();
        let g = x.as_tensor().sqr().unwrap().sqr().unwrap().sum_all().unwrap().backward().unwrap();
        let gx = g.get(x.as_tensor()).unwrap().clone();
        let second = gx.sum_all().unwrap().backward().unwrap();
        let got: Vec<f32> =
            second.get(x.as_tensor()).map(|t| t.to_vec1().unwrap()).unwrap_or_default();
        let truth = [12.0 * 1.5f32 * 1.5, 12.0 * 0.25];
        let right = got.len() == 2 && got.iter().zip(truth).all(|(a, b)| (a - b).abs() < 1e-3 * b);
        let cut = [4.0 * 1.5f32 * 1.5, 4.0 * 0.25];
        assert!(
            got.len() == 2 && got.iter().zip(cut).all(|(a, b)| (a - b).abs() < 1e-3 * b),
            "second derivative {got:?}"
        );
        assert!(!right, "candle now differentiates its gradients exactly ({got:?}): second-order MAML could use autograd directly");
    }

    fn gradient_matches_autograd(dims: &[usize], t: usize, r: usize) {
        {
            let w = weights(dims, t, DType::F32);
            let ws: Vec<Tensor> = w.iter().map(|v| v.as_tensor().clone()).collect();
            let x = crate::kernels::testing::randn(0.0, 1.0, (t, r, dims[0]));
            let y = crate::kernels::testing::randn(0.0, 1.0, (t, r, 3));
            let (loss, grads) = loss_and_grad(&ws, &x, &y).unwrap();
            let auto = mse(&forward(&ws, &x).unwrap().out, &y).unwrap();
            assert!(max_rel(&loss, &auto) < 1e-6);
            let store = auto.sum_all().unwrap().backward().unwrap();
            for (i, (v, g)) in w.iter().zip(&grads).enumerate() {
                let want = store.get(v.as_tensor()).unwrap();
                let e = max_rel(g, want);
                assert!(e < 1e-4, "dims {dims:?} weight {i}: relative error {e:.2e}");
            }
        }
    }

    #[test]
    fn hand_written_gradient_matches_autograd() {
        for (dims, t, r) in [
            (vec![7usize, 16, 12, 3], 2usize, 9usize),
            (vec![5, 3], 1, 4),
            (vec![20, 32, 32, 32, 3], 3, 50),
        ] {
            gradient_matches_autograd(&dims, t, r);
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]

        /// Any depth (1 to 4 layers), width, task and row count.
        #[test]
        fn hand_written_gradient_matches_autograd_on_any_shape(
            input in 1usize..24, hidden in proptest::collection::vec(1usize..40, 0..4), t in 1usize..4, r in 1usize..60, seed in proptest::prelude::any::<u64>(),
        ) {
            crate::kernels::testing::reseed(seed);
            let mut dims = vec![input];
            dims.extend(hidden);
            dims.push(3);
            gradient_matches_autograd(&dims, t, r);
        }
    }

    #[test]
    fn second_order_meta_gradient_matches_finite_differences() {
        // Outer loss after two inner steps, in f64, against central differences.
        let dev = Device::Cpu;
        let dims = [6usize, 8, 3];
        let w = weights(&dims, 1, DType::F64);
        let xs = crate::kernels::testing::randn_f64(0.0, 1.0, (1, 10, 6));
        let ys = crate::kernels::testing::randn_f64(0.0, 1.0, (1, 10, 3));
        let xq = crate::kernels::testing::randn_f64(0.0, 1.0, (1, 7, 6));
        let yq = crate::kernels::testing::randn_f64(0.0, 1.0, (1, 7, 3));
        let lr = Tensor::new(0.3f64, &dev).unwrap();
        let outer = |ws: &[Tensor], first: bool| -> Tensor {
            let (adapted, _) = adapt(ws, &xs, &ys, &lr, 2, first).unwrap();
            mse(&forward(&adapted, &xq).unwrap().out, &yq).unwrap().sum_all().unwrap()
        };
        let ws: Vec<Tensor> = w.iter().map(|v| v.as_tensor().clone()).collect();
        let g2 = outer(&ws, false).backward().unwrap();
        let g1 = outer(&ws, true).backward().unwrap();
        let eps = 1e-5;
        let mut worst_first_order = 0f64;
        for (i, v) in w.iter().enumerate() {
            let base: Vec<f64> = v.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            let analytic: Vec<f64> =
                g2.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let fo: Vec<f64> =
                g1.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            for j in (0..base.len()).step_by(3) {
                let at = |delta: f64| -> f64 {
                    let mut p = base.clone();
                    p[j] += delta;
                    let mut moved = ws.clone();
                    moved[i] = Tensor::from_vec(p, v.as_tensor().shape(), &dev).unwrap();
                    outer(&moved, false).to_scalar::<f64>().unwrap()
                };
                let numeric = (at(eps) - at(-eps)) / (2.0 * eps);
                assert!(
                    (numeric - analytic[j]).abs() < 1e-6 + 1e-4 * numeric.abs(),
                    "weight {i}[{j}]: numeric {numeric}, autograd {}",
                    analytic[j]
                );
                worst_first_order = worst_first_order.max((numeric - fo[j]).abs());
            }
        }
        assert!(
            worst_first_order > 1e-4,
            "first-order MAML should differ from the exact meta-gradient"
        );
    }
}
