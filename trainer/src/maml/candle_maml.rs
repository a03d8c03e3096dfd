//! The candle MAML model as a [`MamlBackend`], for closed-loop evaluation
//! during training: adapts with the model's learned inner learning rate for
//! `eval_adapt_steps` full-batch steps on all demonstrated rows.

use candle_core::{Device, Tensor};
use icrl_env::{Action, DemoEpisode, GoalImage, MamlAgent, MamlBackend, ACTION_DIM, HISTORY_DIM};

use super::mlp;
use super::model::MamlModel;

fn err(e: candle_core::Error) -> icrl_env::Error {
    icrl_env::Error::Policy(e.to_string())
}

/// The candle backend: the current (possibly adapted) weights of one task.
pub struct CandleMaml<'a> {
    model: &'a MamlModel,
    weights: Vec<Tensor>,
    steps: usize,
    name: String,
}

impl<'a> CandleMaml<'a> {
    /// An agent that adapts for `steps` gradient steps on its demonstrations.
    pub fn agent(
        model: &'a MamlModel,
        steps: usize,
        name: impl Into<String>,
    ) -> candle_core::Result<MamlAgent<CandleMaml<'a>>> {
        Ok(MamlAgent::new(CandleMaml {
            model,
            weights: model.task_weights(1)?,
            steps,
            name: name.into(),
        }))
    }
}

impl MamlBackend for CandleMaml<'_> {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn encode(&mut self, goal: &GoalImage) -> icrl_env::Result<Vec<f32>> {
        let s = goal.size;
        let run = || -> candle_core::Result<Vec<f32>> {
            let img = Tensor::from_vec(goal.pixels.clone(), (1, 1, s, s), &Device::Cpu)?;
            self.model.encoder.forward(&img)?.flatten_all()?.to_vec1()
        };
        run().map_err(err)
    }

    fn reset_weights(&mut self) -> icrl_env::Result<()> {
        self.weights = self.model.task_weights(1).map_err(err)?;
        Ok(())
    }

    fn adapt(&mut self, demos: &[DemoEpisode]) -> icrl_env::Result<()> {
        let run = || -> candle_core::Result<Vec<Tensor>> {
            let dev = Device::Cpu;
            let rows: usize = demos.iter().map(|d| d.len()).sum();
            let mut x = Vec::new();
            let mut y = Vec::with_capacity(rows * ACTION_DIM);
            for d in demos {
                let e = Tensor::from_slice(&d.embedding, d.embedding.len(), &dev)?;
                let h = Tensor::from_slice(&d.history, (d.len(), HISTORY_DIM), &dev)?;
                x.push(MamlModel::inputs(&e, &h)?);
                y.extend_from_slice(&d.actions);
            }
            let x = Tensor::cat(&x, 0)?.unsqueeze(0)?;
            let y = Tensor::from_vec(y, (1, rows, ACTION_DIM), &dev)?;
            let lr = self.model.inner_lr()?.detach();
            let (w, _) = mlp::adapt(&self.weights, &x, &y, &lr, self.steps, true)?;
            w.into_iter().map(|t| Ok(t.detach())).collect()
        };
        self.weights = run().map_err(err)?;
        Ok(())
    }

    fn act(&mut self, embedding: &[f32], history: &[f32; HISTORY_DIM]) -> icrl_env::Result<Action> {
        let run = || -> candle_core::Result<Action> {
            let mut row = embedding.to_vec();
            row.extend_from_slice(history);
            let x = Tensor::from_vec(row, (1, 1, embedding.len() + HISTORY_DIM), &Device::Cpu)?;
            let v: Vec<f32> = mlp::forward(&self.weights, &x)?.out.flatten_all()?.to_vec1()?;
            Ok(Action { x: v[0], y: v[1], lift: v[2] })
        };
        run().map_err(err)
    }
}
