//! Named, seeded parameters. candle's CPU RNG cannot be seeded, so this
//! `VarBuilder` backend draws every initial value from a ChaCha stream keyed by
//! (run seed, parameter name): the same seed gives the same weights, whatever
//! order the model asks for them.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::init::{FanInOut, NonLinearity, NormalOrUniform};
use candle_nn::{Init, VarBuilder};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

/// The trainable parameters of a model, by name.
#[derive(Clone)]
pub struct Params {
    seed: u64,
    vars: Arc<Mutex<BTreeMap<String, Var>>>,
}

impl Params {
    /// An empty store whose initial values derive from `seed`.
    pub fn new(seed: u64) -> Self {
        Self { seed, vars: Arc::new(Mutex::new(BTreeMap::new())) }
    }

    /// A `VarBuilder` that creates (or returns) parameters here.
    pub fn var_builder(&self, dev: &Device) -> VarBuilder<'static> {
        VarBuilder::from_backend(Box::new(self.clone()), DType::F32, dev.clone())
    }

    /// Every parameter, sorted by name.
    pub fn named(&self) -> Vec<(String, Var)> {
        self.vars
            .lock()
            .expect("parameter lock")
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    /// Total number of scalars.
    pub fn count(&self) -> usize {
        self.named().iter().map(|(_, v)| v.elem_count()).sum()
    }

    /// The current values as tensors, by name.
    pub fn tensors(&self) -> BTreeMap<String, Tensor> {
        self.named().into_iter().map(|(k, v)| (k, v.as_tensor().clone())).collect()
    }

    /// A copy of every parameter on `dev` (the same seed and names, storage
    /// of its own), e.g. a GPU run's weights on the host for evaluation and
    /// export.
    pub fn to_device(&self, dev: &Device) -> Result<Params> {
        let copy =
            |t: &Tensor| if t.device().same_device(dev) { t.copy() } else { t.to_device(dev) };
        let vars = self
            .named()
            .into_iter()
            .map(|(name, var)| Ok((name, Var::from_tensor(&copy(var.as_tensor())?)?)))
            .collect::<Result<_>>()?;
        Ok(Params { seed: self.seed, vars: Arc::new(Mutex::new(vars)) })
    }

    /// Overwrites every parameter from `values` (names and shapes must match;
    /// the values move to the parameter's device).
    pub fn load(&self, values: &std::collections::HashMap<String, Tensor>) -> Result<()> {
        for (name, var) in self.named() {
            let t = values.get(&name).ok_or_else(|| {
                candle_core::Error::Msg(format!("checkpoint lacks parameter {name}"))
            })?;
            if t.dims() != var.dims() {
                candle_core::bail!(
                    "parameter {name}: checkpoint shape {:?}, model shape {:?}",
                    t.dims(),
                    var.dims()
                );
            }
            var.set(&t.to_device(var.device())?)?;
        }
        Ok(())
    }

    fn init(&self, shape: &Shape, name: &str, init: Init, dev: &Device) -> Result<Tensor> {
        let n = shape.elem_count();
        let key = name.bytes().fold(self.seed ^ 0xCBF2_9CE4_8422_2325, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01B3)
        });
        let mut rng = ChaCha8Rng::seed_from_u64(key);
        let dims = shape.dims();
        let fan_in: usize = dims.iter().skip(1).product::<usize>().max(1);
        let fan_out: usize =
            dims.first().copied().unwrap_or(1) * dims.iter().skip(2).product::<usize>().max(1);
        let data: Vec<f32> = match init {
            Init::Const(c) => vec![c as f32; n],
            Init::Randn { mean, stdev } => {
                let d =
                    Normal::new(mean, stdev).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
                (0..n).map(|_| d.sample(&mut rng) as f32).collect()
            }
            Init::Uniform { lo, up } => {
                let d = Uniform::new(lo, up);
                (0..n).map(|_| d.sample(&mut rng) as f32).collect()
            }
            Init::Kaiming { dist, fan, non_linearity } => {
                let fan = match fan {
                    FanInOut::FanIn => fan_in,
                    FanInOut::FanOut => fan_out,
                } as f64;
                let gain = match non_linearity {
                    NonLinearity::ReLU => 2f64.sqrt(),
                    NonLinearity::Tanh => 5.0 / 3.0,
                    _ => 1.0,
                };
                let std = gain / fan.sqrt();
                match dist {
                    NormalOrUniform::Normal => {
                        let d = Normal::new(0.0, std)
                            .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
                        (0..n).map(|_| d.sample(&mut rng) as f32).collect()
                    }
                    NormalOrUniform::Uniform => {
                        let b = 3f64.sqrt() * std;
                        let d = Uniform::new(-b, b);
                        (0..n).map(|_| d.sample(&mut rng) as f32).collect()
                    }
                }
            }
        };
        Tensor::from_vec(data, shape.clone(), dev)
    }
}

impl candle_nn::var_builder::SimpleBackend for Params {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        if let Some(v) = self.vars.lock().expect("parameter lock").get(name) {
            if v.shape() != &s {
                candle_core::bail!(
                    "parameter {name} requested with shape {s:?}, has {:?}",
                    v.shape()
                );
            }
            return Ok(v.as_tensor().clone());
        }
        let t = self.init(&s, name, h, dev)?.to_dtype(dtype)?;
        let var = Var::from_tensor(&t)?;
        let out = var.as_tensor().clone();
        self.vars.lock().expect("parameter lock").insert(name.to_string(), var);
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        self.vars
            .lock()
            .expect("parameter lock")
            .get(name)
            .map(|v| v.as_tensor().clone())
            .ok_or_else(|| candle_core::Error::Msg(format!("no parameter {name}")))
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.vars.lock().expect("parameter lock").contains_key(name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_device_copy_has_the_same_values_and_its_own_storage() {
        let params = Params::new(3);
        let vb = params.var_builder(&Device::Cpu);
        vb.get_with_hints((4, 5), "a.weight", Init::Randn { mean: 0.0, stdev: 1.0 }).unwrap();
        vb.get_with_hints(5, "a.bias", Init::Const(0.5)).unwrap();
        let copy = params.to_device(&Device::Cpu).unwrap();
        let (orig, copied) = (params.tensors(), copy.tensors());
        assert_eq!(orig.keys().collect::<Vec<_>>(), copied.keys().collect::<Vec<_>>());
        for (name, t) in &orig {
            assert_eq!(
                t.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                copied[name].flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                "{name}"
            );
        }
        // Writing the copy leaves the original alone.
        let (_, var) = copy.named().into_iter().find(|(n, _)| n == "a.bias").unwrap();
        var.set(&Tensor::zeros(5, DType::F32, &Device::Cpu).unwrap()).unwrap();
        assert_eq!(params.tensors()["a.bias"].to_vec1::<f32>().unwrap(), vec![0.5; 5]);
    }
}
