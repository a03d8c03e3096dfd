//! What an evaluation measures beyond the zero- and one-shot table: the
//! ablations, the oracles, the attempts curve and its exploration, the
//! suboptimal demonstrations and the order-free score. One struct, which
//! `icrl-run eval` flattens into its arguments, a sweep file's `[eval]`
//! table holds, Python's `icrl.evaluate` fills from its keywords and
//! [`crate::EvalSpec`] carries; checked once, by [`EvalMeasures::validate`].

use icrl_env::GoalBlanking;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The measurements an evaluation adds to its table; the default adds none.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
#[serde(default)]
pub struct EvalMeasures {
    /// Also evaluate with every fed-back reward replaced by the expert's expected reward.
    #[cfg_attr(feature = "cli", arg(long))]
    pub constant_reward: bool,
    /// Also evaluate with blank goal images: `trial` (the episodes the
    /// model writes; demonstrations keep theirs) or `all`.
    #[cfg_attr(feature = "cli", arg(long, value_name = "trial|all"))]
    pub blank_goal: Option<GoalBlanking>,
    /// Also evaluate the drawing-order oracles, told each trial's dynamics
    /// and ink but not its stroke order: `order-blind` (the geometric
    /// median over all orders, open loop), `order-mean` (their mean, the
    /// squared-error optimum), `order-demo` (in the order the
    /// demonstration suggests), `order-search` (posterior
    /// sampling over orders, updated by the rewards) and `order-canonical`
    /// (the same search, deterministic).
    #[cfg_attr(feature = "cli", arg(long))]
    pub oracles: bool,
    /// Also play N attempts at each task with no demonstration, each after
    /// the model's own earlier attempts and their rewards (attempt 1 is
    /// zero-shot), with the reward-learning references on the same tasks:
    /// `reward-trilateration` (rewards only), `reward-image` (told what the
    /// model is told: the image and its own actions, pens and rewards),
    /// `reward-continuity` (told the same, and using that the strokes'
    /// points follow one another), `reward-ink` (privileged: told the ink
    /// through the true dynamics), `mean` and, with N >= 2, the continuity
    /// floor after the model's own attempt 1 (`<model> then
    /// reward-continuity`). The model's block_size must hold N episodes.
    #[cfg_attr(feature = "cli", arg(long, value_name = "N", default_value_t = 0))]
    pub attempts: usize,
    /// With --attempts: also play every policy's curve exploring, with
    /// Gaussian noise of this deviation on the actions of all attempts but
    /// the last.
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "SD", default_value_t = 0.0, requires = "attempts")
    )]
    pub attempt_noise: f32,
    /// With --attempts: play the exploring curves with the model's own
    /// learned deviations (a model trained with `explore.learned`; its
    /// metadata `attempt_scales`), the references with the same ones.
    #[cfg_attr(
        feature = "cli",
        arg(long, requires = "attempts", conflicts_with = "attempt_noise")
    )]
    pub attempt_noise_learned: bool,
    /// With --attempts: also play the model's curve with every reward it
    /// reads replaced by the mean reward of its own curve (the rewards
    /// ablation: what is left of the gain is not the rewards').
    #[cfg_attr(feature = "cli", arg(long = "ablate-rewards", requires = "attempts"))]
    pub attempts_reward_ablation: bool,
    /// Also prompt the model with suboptimal demonstrations: at each of
    /// these deviations (comma-separated), the expert's actions with
    /// that much Gaussian noise executed, rewards true; each level again
    /// with the rewards replaced by their mean (the paper's section 3.1).
    #[cfg_attr(feature = "cli", arg(long, value_name = "SD,..", value_delimiter = ','))]
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub demo_noise: Vec<f32>,
    /// Also score the one-shot trials order-free: against the trial's ink
    /// in its best stroke order and directions (which a goal image does
    /// not show), for the model and the references.
    #[cfg_attr(feature = "cli", arg(long))]
    pub order_free: bool,
}

impl EvalMeasures {
    /// The keys of a sweep file's `[eval]` table that these measurements take.
    pub const KEYS: [&'static str; 9] = [
        "constant_reward",
        "blank_goal",
        "oracles",
        "attempts",
        "attempt_noise",
        "attempt_noise_learned",
        "attempts_reward_ablation",
        "demo_noise",
        "order_free",
    ];

    /// Refuses settings no evaluation can play, naming the setting: a
    /// deviation that is negative, infinite or NaN (a demonstration noise also
    /// above 1), or a given and a learned exploration at once.
    pub fn validate(&self) -> Result<()> {
        if !(self.attempt_noise.is_finite() && self.attempt_noise >= 0.0) {
            return Err(Error::BadInput(format!(
                "the attempt noise must be finite and >= 0, got {}",
                self.attempt_noise
            )));
        }
        if self.attempt_noise_learned && self.attempt_noise > 0.0 {
            return Err(Error::BadInput(
                "the learned attempt noise replaces a given one: ask for one of them".into(),
            ));
        }
        if let Some(sd) = self.demo_noise.iter().find(|sd| !(0.0..=1.0).contains(*sd)) {
            return Err(Error::BadInput(format!(
                "a demonstration noise must be finite and in [0, 1], got {sd}"
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_keys_are_the_fields() {
        let all = EvalMeasures { demo_noise: vec![0.1], ..Default::default() };
        let json = serde_json::to_value(all).unwrap();
        let mut fields: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
        let mut keys = EvalMeasures::KEYS.to_vec();
        fields.sort();
        keys.sort();
        assert_eq!(fields, keys);
    }

    #[test]
    fn bad_deviations_are_refused_by_name() {
        let bad = |m: EvalMeasures| m.validate().unwrap_err().to_string();
        assert!(bad(EvalMeasures { attempt_noise: f32::NAN, ..Default::default() })
            .contains("attempt noise"));
        assert!(bad(EvalMeasures { attempt_noise: -0.1, ..Default::default() })
            .contains("attempt noise"));
        assert!(bad(EvalMeasures {
            attempt_noise: 0.1,
            attempt_noise_learned: true,
            ..Default::default()
        })
        .contains("replaces"));
        assert!(bad(EvalMeasures { demo_noise: vec![0.1, f32::INFINITY], ..Default::default() })
            .contains("demonstration noise"));
        assert!(EvalMeasures { attempts: 4, attempt_noise: 0.1, ..Default::default() }
            .validate()
            .is_ok());
    }
}
