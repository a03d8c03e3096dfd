//! AdamW with decoupled weight decay, global-norm gradient clipping, and the
//! warmup-then-cosine learning-rate schedule. Its moments can be saved and
//! restored, so a resumed run continues the same curve.
//!
//! On the CPU the update runs as one pass over each parameter's values
//! (weight, gradient and both moments together, split across threads) rather
//! than a dozen tensor ops that each allocate and traverse the whole
//! parameter. A parameter on a GPU keeps its moments there and is updated by
//! the same formula in tensor ops (no copy to the host).

use std::collections::HashMap;

use candle_core::{backprop::GradStore, CpuStorage, Device, Result, Storage, Tensor, Var};
use rayon::prelude::*;

use crate::config::OptimConfig;

/// The learning rate at `step` (0-based): linear warmup over `warmup_steps`, then
/// cosine decay from `lr` to `min_lr` at `total` steps.
pub fn lr_at(cfg: &OptimConfig, step: usize, total: usize) -> f64 {
    if step < cfg.warmup_steps {
        // warmup: lr * (step + 1) / warmup
        return cfg.lr * (step + 1) as f64 / cfg.warmup_steps as f64;
    }
    let span = total.saturating_sub(cfg.warmup_steps).max(1);
    let progress = ((step - cfg.warmup_steps) as f64 / span as f64).min(1.0);
    // cosine from 1 to 0 over the remaining steps
    let cos = 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
    cfg.min_lr + (cfg.lr - cfg.min_lr) * cos
}

/// Runs `f` on the values of a CPU f32 tensor (copied to a contiguous
/// layout first when it is not one).
fn with_values<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let (Storage::Cpu(CpuStorage::F32(v)), Some((a, b))) = (&*storage, layout.contiguous_offsets())
    else {
        candle_core::bail!("optimizer: expected a contiguous f32 CPU tensor")
    };
    Ok(f(&v[a..b]))
}

/// Values per parallel task of the update.
const CHUNK: usize = 16 * 1024;

/// The global L2 norm of a list of gradients.
pub fn global_norm(grads: &[Option<Tensor>]) -> Result<f64> {
    let mut total = 0f64;
    // A GPU's sums stay there until one read at the end (one device sync, not one per parameter).
    let mut on_device = Vec::new();
    for g in grads.iter().flatten() {
        if g.device().is_cpu() {
            total += with_values(g, |v| {
                v.par_chunks(CHUNK)
                    .map(|c| c.iter().map(|x| (*x as f64) * (*x as f64)).sum::<f64>())
                    .sum::<f64>()
            })?;
        } else {
            on_device.push(g.sqr()?.sum_all()?);
        }
    }
    if !on_device.is_empty() {
        total += Tensor::stack(&on_device, 0)?.sum_all()?.to_scalar::<f32>()? as f64;
    }
    Ok(total.sqrt())
}

/// The factor that clips a gradient of global norm `norm` to at most `max_norm`
/// (1 when it is within, or when clipping is off: `max_norm <= 0`).
pub fn clip_factor(norm: f64, max_norm: f64) -> f64 {
    if max_norm > 0.0 && norm > max_norm {
        max_norm / norm
    } else {
        1.0
    }
}

/// A parameter's Adam moments: host vectors for a CPU parameter (updated in
/// the one-pass loop), tensors on the parameter's device otherwise.
enum Moments {
    Host { m: Vec<f32>, v: Vec<f32> },
    Device { m: Tensor, v: Tensor },
}

impl Moments {
    /// Zero moments for `var`, kept where it lives.
    fn zeros(var: &Var) -> Result<Moments> {
        Ok(if var.device().is_cpu() {
            let n = var.elem_count();
            Moments::Host { m: vec![0.0; n], v: vec![0.0; n] }
        } else {
            Moments::Device { m: var.as_tensor().zeros_like()?, v: var.as_tensor().zeros_like()? }
        })
    }

    /// Zero moments as device tensors, whatever the device (to test the GPU
    /// path's arithmetic on the CPU).
    #[cfg(test)]
    fn zeros_as_tensors(var: &Var) -> Result<Moments> {
        Ok(Moments::Device { m: var.as_tensor().zeros_like()?, v: var.as_tensor().zeros_like()? })
    }
}

/// One named parameter with its Adam moments.
struct Slot {
    name: String,
    var: Var,
    moments: Moments,
    decay: bool,
    /// Its learning rate as a multiple of the schedule's (1 but where set).
    lr_factor: f32,
}

/// The scalars of one AdamW step.
#[derive(Clone, Copy)]
struct StepScalars {
    b1: f32,
    b2: f32,
    bc1: f32,
    bc2: f32,
    eps: f32,
    lr: f32,
    scale: f32,
}

/// The update of a CPU parameter in one pass over its values.
fn step_host(
    var: &Var,
    name: &str,
    (m, v): (&mut [f32], &mut [f32]),
    g: &Tensor,
    k: StepScalars,
    shrink: f32,
) -> Result<()> {
    let StepScalars { b1, b2, bc1, bc2, eps, lr, scale } = k;
    let mut w = with_values(var.as_tensor(), <[f32]>::to_vec)?;
    with_values(g, |g| {
        if g.len() != w.len() {
            return Err(candle_core::Error::Msg(format!(
                "optimizer: {name} has {} values but {} gradients",
                w.len(),
                g.len()
            )));
        }
        w.par_chunks_mut(CHUNK)
            .zip(m.par_chunks_mut(CHUNK))
            .zip(v.par_chunks_mut(CHUNK).zip(g.par_chunks(CHUNK)))
            .for_each(|((w, m), (v, g))| {
                for i in 0..w.len() {
                    let gi = g[i] * scale;
                    m[i] = b1 * m[i] + (1.0 - b1) * gi;
                    v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
                    let update = (m[i] / bc1) / ((v[i] / bc2).sqrt() + eps);
                    w[i] = w[i] * shrink - lr * update;
                }
            });
        Ok(())
    })??;
    var.set(&Tensor::from_vec(w, var.shape(), &Device::Cpu)?)
}

/// The same update in tensor ops on the parameter's device.
fn step_device(
    var: &Var,
    name: &str,
    (m, v): (&mut Tensor, &mut Tensor),
    g: &Tensor,
    k: StepScalars,
    shrink: f32,
) -> Result<()> {
    if g.dims() != var.dims() {
        candle_core::bail!(
            "optimizer: {name} has shape {:?} but its gradient {:?}",
            var.dims(),
            g.dims()
        );
    }
    let f = |x: f32| x as f64;
    let g = g.affine(f(k.scale), 0.0)?;
    *m = (m.affine(f(k.b1), 0.0)? + g.affine(f(1.0 - k.b1), 0.0)?)?;
    *v = (v.affine(f(k.b2), 0.0)? + g.sqr()?.affine(f(1.0 - k.b2), 0.0)?)?;
    let denom = v.affine(1.0 / f(k.bc2), 0.0)?.sqrt()?.affine(1.0, f(k.eps))?;
    let update = m.affine(1.0 / f(k.bc1), 0.0)?.div(&denom)?;
    let w = (var.as_tensor().affine(f(shrink), 0.0)? - update.affine(f(k.lr), 0.0)?)?;
    var.set(&w)
}

/// AdamW over named variables.
pub struct AdamW {
    slots: Vec<Slot>,
    cfg: OptimConfig,
    /// Optimiser steps taken.
    pub t: usize,
}

impl AdamW {
    /// Weight decay applies to names ending in `.weight` with two or more
    /// dimensions, except the position table `wpe`.
    pub fn new(named: Vec<(String, Var)>, cfg: OptimConfig) -> Result<Self> {
        let slots = named
            .into_iter()
            .map(|(name, var)| {
                let decay =
                    name.ends_with(".weight") && var.rank() >= 2 && !name.starts_with("wpe");
                Ok(Slot { moments: Moments::zeros(&var)?, name, var, decay, lr_factor: 1.0 })
            })
            .collect::<Result<_>>()?;
        Ok(Self { slots, cfg, t: 0 })
    }

    /// Trains the parameter `name` at `factor` times the schedule's learning
    /// rate (a parameter of another scale, such as a log-deviation learned
    /// by policy gradient); an unknown name is an error.
    pub fn set_lr_factor(&mut self, name: &str, factor: f64) -> Result<()> {
        let slot = self.slots.iter_mut().find(|s| s.name == name);
        let slot = slot.ok_or_else(|| {
            candle_core::Error::Msg(format!("optimizer: no parameter {name} to set the rate of"))
        })?;
        slot.lr_factor = factor as f32;
        Ok(())
    }

    /// One update from a `GradStore`.
    pub fn step(&mut self, grads: &GradStore, lr: f64, scale: f64) -> Result<()> {
        let g: Vec<Option<Tensor>> =
            self.slots.iter().map(|s| grads.get(s.var.as_tensor()).cloned()).collect();
        self.step_with(&g, lr, scale)
    }

    /// One update with learning rate `lr` from gradients in parameter order (the
    /// order of [`crate::params::Params::named`]); they are scaled by `scale` first
    /// (clipping, accumulation). Parameters change in place.
    pub fn step_with(&mut self, grads: &[Option<Tensor>], lr: f64, scale: f64) -> Result<()> {
        self.t += 1;
        let (b1, b2) = (self.cfg.beta1, self.cfg.beta2);
        let bc1 = 1.0 - b1.powi(self.t as i32);
        let bc2 = 1.0 - b2.powi(self.t as i32);
        let k = StepScalars {
            b1: b1 as f32,
            b2: b2 as f32,
            bc1: bc1 as f32,
            bc2: bc2 as f32,
            eps: self.cfg.eps as f32,
            lr: lr as f32,
            scale: scale as f32,
        };
        for (s, g) in self.slots.iter_mut().zip(grads) {
            let Some(g) = g else { continue };
            let k = StepScalars { lr: k.lr * s.lr_factor, ..k };
            let shrink = if s.decay && self.cfg.weight_decay > 0.0 {
                1.0 - k.lr * self.cfg.weight_decay as f32
            } else {
                1.0
            };
            match &mut s.moments {
                Moments::Host { m, v } => step_host(&s.var, &s.name, (m, v), g, k, shrink)?,
                Moments::Device { m, v } => step_device(&s.var, &s.name, (m, v), g, k, shrink)?,
            }
        }
        Ok(())
    }

    /// The moments as named host tensors (`{name}.m`, `{name}.v`) for a checkpoint.
    pub fn state(&self) -> Result<HashMap<String, Tensor>> {
        let mut out = HashMap::new();
        for s in &self.slots {
            let (m, v) = match &s.moments {
                Moments::Host { m, v } => {
                    let host = |x: &[f32]| Tensor::from_slice(x, s.var.shape(), &Device::Cpu);
                    (host(m)?, host(v)?)
                }
                Moments::Device { m, v } => {
                    (m.to_device(&Device::Cpu)?, v.to_device(&Device::Cpu)?)
                }
            };
            out.insert(format!("{}.m", s.name), m);
            out.insert(format!("{}.v", s.name), v);
        }
        Ok(out)
    }

    /// Restores moments saved by [`AdamW::state`].
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>, t: usize) -> Result<()> {
        for s in &mut self.slots {
            let (Some(m), Some(v)) =
                (state.get(&format!("{}.m", s.name)), state.get(&format!("{}.v", s.name)))
            else {
                candle_core::bail!("optimizer state lacks the moments of {}", s.name)
            };
            if m.dims() != s.var.dims() || v.dims() != s.var.dims() {
                candle_core::bail!(
                    "optimizer state of {}: moments {:?} / {:?}, parameter {:?}",
                    s.name,
                    m.dims(),
                    v.dims(),
                    s.var.dims()
                );
            }
            s.moments = match s.moments {
                Moments::Host { .. } => Moments::Host {
                    m: with_values(m, <[f32]>::to_vec)?,
                    v: with_values(v, <[f32]>::to_vec)?,
                },
                Moments::Device { .. } => Moments::Device {
                    m: m.to_device(s.var.device())?,
                    v: v.to_device(s.var.device())?,
                },
            };
        }
        self.t = t;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_warms_up_then_decays_to_min() {
        let cfg = OptimConfig { lr: 1.0, min_lr: 0.1, warmup_steps: 10, ..Default::default() };
        assert!((lr_at(&cfg, 0, 100) - 0.1).abs() < 1e-12);
        assert!((lr_at(&cfg, 9, 100) - 1.0).abs() < 1e-12);
        assert!((lr_at(&cfg, 10, 100) - 1.0).abs() < 1e-12);
        assert!((lr_at(&cfg, 55, 100) - 0.55).abs() < 1e-9);
        assert!((lr_at(&cfg, 100, 100) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_tensor_update_matches_the_host_one() {
        // The GPU path's arithmetic, run on the CPU, against the one-pass loop.
        let init = crate::kernels::testing::randn(0.0, 1.0, (7, 33));
        let (a, b) =
            (Var::from_tensor(&init).unwrap(), Var::from_tensor(&init.copy().unwrap()).unwrap());
        let cfg = OptimConfig { weight_decay: 0.1, ..Default::default() };
        let mut host = AdamW::new(vec![("w.weight".into(), a.clone())], cfg.clone()).unwrap();
        let mut tensor = AdamW::new(vec![("w.weight".into(), b.clone())], cfg).unwrap();
        tensor.slots[0].moments = Moments::zeros_as_tensors(&b).unwrap();
        for step in 0..5 {
            let g = crate::kernels::testing::randn(0.0, 1.0 + step as f32, (7, 33));
            host.step_with(&[Some(g.clone())], 1e-2, 0.7).unwrap();
            tensor.step_with(&[Some(g)], 1e-2, 0.7).unwrap();
        }
        let diff = (a.as_tensor() - b.as_tensor())
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(diff < 1e-5, "max difference {diff}");
        let (hs, ts) = (host.state().unwrap(), tensor.state().unwrap());
        for key in ["w.weight.m", "w.weight.v"] {
            let d = (&hs[key] - &ts[key])
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(d < 1e-5, "{key}: {d}");
            assert!(ts[key].device().is_cpu());
        }
        // A restored state lands where the moments live.
        tensor.load_state(&hs, host.t).unwrap();
        assert!(matches!(tensor.slots[0].moments, Moments::Device { .. }));
        let wrong =
            Tensor::zeros((3, 3), candle_core::DType::F32, &candle_core::Device::Cpu).unwrap();
        let e = tensor.step_with(&[Some(wrong)], 1e-2, 1.0).unwrap_err().to_string();
        assert!(e.contains("w.weight"), "{e}");
    }

    #[test]
    fn a_rate_factor_scales_one_parameters_step() {
        let dev = Device::Cpu;
        let (a, b) = (
            Var::zeros(3, candle_core::DType::F32, &dev).unwrap(),
            Var::zeros(3, candle_core::DType::F32, &dev).unwrap(),
        );
        let cfg = OptimConfig { weight_decay: 0.0, ..Default::default() };
        let mut opt =
            AdamW::new(vec![("a".into(), a.clone()), ("b".into(), b.clone())], cfg).unwrap();
        opt.set_lr_factor("b", 10.0).unwrap();
        assert!(opt.set_lr_factor("c", 2.0).is_err());
        let g = Tensor::new(&[1f32, -2.0, 0.5], &dev).unwrap();
        opt.step_with(&[Some(g.clone()), Some(g)], 1e-3, 1.0).unwrap();
        let (a, b): (Vec<f32>, Vec<f32>) =
            (a.as_tensor().to_vec1().unwrap(), b.as_tensor().to_vec1().unwrap());
        for (x, y) in a.iter().zip(&b) {
            assert!((y - 10.0 * x).abs() < 1e-6 && x.abs() > 1e-4, "{a:?} {b:?}");
        }
    }

    #[test]
    fn adamw_minimises_a_quadratic() {
        let dev = candle_core::Device::Cpu;
        let x = Var::from_tensor(&Tensor::new(&[3.0f32, -2.0], &dev).unwrap()).unwrap();
        let mut opt = AdamW::new(
            vec![("x".into(), x.clone())],
            OptimConfig { weight_decay: 0.0, ..Default::default() },
        )
        .unwrap();
        for _ in 0..500 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            opt.step(&g, 0.05, 1.0).unwrap();
        }
        let v: Vec<f32> = x.as_tensor().to_vec1().unwrap();
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
    }
}
