//! AdamW with decoupled weight decay, global-norm gradient clipping, and the
//! warmup-then-cosine learning-rate schedule. Its moments can be saved and
//! restored, so a resumed run continues the same curve.
//!
//! The update runs as one pass over each parameter's values (weight,
//! gradient and both moments together, split across threads) rather than
//! a dozen tensor ops that each allocate and traverse the whole parameter.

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
    let (Storage::Cpu(CpuStorage::F32(v)), Some((a, b))) = (&*storage, layout.contiguous_offsets()) else {
        candle_core::bail!("optimizer: expected a contiguous f32 CPU tensor")
    };
    Ok(f(&v[a..b]))
}

/// Values per parallel task of the update.
const CHUNK: usize = 16 * 1024;

/// The global L2 norm of a list of gradients.
pub fn global_norm(grads: &[Option<Tensor>]) -> Result<f64> {
    let mut total = 0f64;
    for g in grads.iter().flatten() {
        total += with_values(g, |v| v.par_chunks(CHUNK).map(|c| c.iter().map(|x| (*x as f64) * (*x as f64)).sum::<f64>()).sum::<f64>())?;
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

/// One named parameter with its Adam moments.
struct Slot {
    name: String,
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
    decay: bool,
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
                let decay = name.ends_with(".weight") && var.rank() >= 2 && !name.starts_with("wpe");
                let n = var.elem_count();
                Ok(Slot { m: vec![0.0; n], v: vec![0.0; n], name, var, decay })
            })
            .collect::<Result<_>>()?;
        Ok(Self { slots, cfg, t: 0 })
    }

    /// One update from a `GradStore`.
    pub fn step(&mut self, grads: &GradStore, lr: f64, scale: f64) -> Result<()> {
        let g: Vec<Option<Tensor>> = self.slots.iter().map(|s| grads.get(s.var.as_tensor()).cloned()).collect();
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
        let (b1, b2, bc1, bc2, eps, lr, scale) = (b1 as f32, b2 as f32, bc1 as f32, bc2 as f32, self.cfg.eps as f32, lr as f32, scale as f32);
        for (s, g) in self.slots.iter_mut().zip(grads) {
            let Some(g) = g else { continue };
            let shrink = if s.decay && self.cfg.weight_decay > 0.0 { 1.0 - lr * self.cfg.weight_decay as f32 } else { 1.0 };
            let mut w = with_values(s.var.as_tensor(), <[f32]>::to_vec)?;
            let (m, v) = (&mut s.m, &mut s.v);
            let name = &s.name;
            with_values(g, |g| {
                if g.len() != w.len() {
                    return Err(candle_core::Error::Msg(format!("optimizer: {name} has {} values but {} gradients", w.len(), g.len())));
                }
                w.par_chunks_mut(CHUNK).zip(m.par_chunks_mut(CHUNK)).zip(v.par_chunks_mut(CHUNK).zip(g.par_chunks(CHUNK))).for_each(|((w, m), (v, g))| {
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
            s.var.set(&Tensor::from_vec(w, s.var.shape(), &Device::Cpu)?)?;
        }
        Ok(())
    }

    /// The moments as named tensors (`{name}.m`, `{name}.v`) for a checkpoint.
    pub fn state(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for s in &self.slots {
            for (suffix, values) in [("m", &s.m), ("v", &s.v)] {
                let t = Tensor::from_slice(values, s.var.shape(), &Device::Cpu).expect("moments match their parameter's shape");
                out.insert(format!("{}.{suffix}", s.name), t);
            }
        }
        out
    }

    /// Restores moments saved by [`AdamW::state`].
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>, t: usize) -> Result<()> {
        for s in &mut self.slots {
            let (Some(m), Some(v)) = (state.get(&format!("{}.m", s.name)), state.get(&format!("{}.v", s.name))) else {
                candle_core::bail!("optimizer state lacks the moments of {}", s.name)
            };
            if m.dims() != s.var.dims() || v.dims() != s.var.dims() {
                candle_core::bail!("optimizer state of {}: moments {:?} / {:?}, parameter {:?}", s.name, m.dims(), v.dims(), s.var.dims());
            }
            s.m = with_values(m, <[f32]>::to_vec)?;
            s.v = with_values(v, <[f32]>::to_vec)?;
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
    fn adamw_minimises_a_quadratic() {
        let dev = candle_core::Device::Cpu;
        let x = Var::from_tensor(&Tensor::new(&[3.0f32, -2.0], &dev).unwrap()).unwrap();
        let mut opt = AdamW::new(vec![("x".into(), x.clone())], OptimConfig { weight_decay: 0.0, ..Default::default() }).unwrap();
        for _ in 0..500 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            opt.step(&g, 0.05, 1.0).unwrap();
        }
        let v: Vec<f32> = x.as_tensor().to_vec1().unwrap();
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
    }
}
