//! PPO hyper-parameters (UniDexGrasp++ Table 5).

use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// PPO settings; defaults are the paper's Table 5 values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Parallel environments. Default 64 (the paper uses 1,024 in Isaac Gym).
    pub num_envs: usize,
    /// Rollout steps per env per update. Default 8.
    pub rollout_steps: usize,
    /// Learning epochs per update. Default 5.
    pub epochs: usize,
    /// Minibatches per epoch. Default 4.
    pub minibatches: usize,
    /// PPO clip range ε. Default 0.2.
    pub clip_range: f32,
    /// Discount γ. Default 0.96.
    pub gamma: f32,
    /// GAE parameter λ. Default 0.95.
    pub gae_lambda: f32,
    /// Entropy coefficient. Default 0.
    pub entropy_coef: f32,
    /// Value-loss coefficient. Default 1.0.
    pub value_coef: f32,
    /// Global gradient-norm clip. Default 1.0.
    pub max_grad_norm: f32,
    /// Initial learning rate. Default 3e-4.
    pub learning_rate: f32,
    /// Desired KL of the adaptive learning-rate schedule. Default 0.016, the value of the
    /// released UniDexGrasp code; Table 5 prints 0.16. Set `0` to keep the rate fixed.
    pub desired_kl: f32,
    /// Initial policy standard deviation (learned log-std). Default 0.8.
    pub init_std: f32,
    /// Observation clip after normalisation. Default 5.
    pub clip_observations: f32,
    /// Action clip. Default 1.
    pub clip_actions: f32,
    /// Hidden layer widths of actor and critic (ELU). Default [1024, 1024, 512, 512].
    pub hidden: Vec<usize>,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            num_envs: 64,
            rollout_steps: 8,
            epochs: 5,
            minibatches: 4,
            clip_range: 0.2,
            gamma: 0.96,
            gae_lambda: 0.95,
            entropy_coef: 0.0,
            value_coef: 1.0,
            max_grad_norm: 1.0,
            learning_rate: 3e-4,
            desired_kl: 0.016,
            init_std: 0.8,
            clip_observations: 5.0,
            clip_actions: 1.0,
            hidden: vec![1024, 1024, 512, 512],
        }
    }
}

impl PpoConfig {
    /// Checks value ranges; errors name the field.
    pub fn validate(&self, source_name: &str) -> Result<()> {
        let bad = |field: &str, message: &str| {
            Err(TrainError::Config {
                source_name: source_name.into(),
                field: format!("ppo.{field}"),
                message: message.into(),
            })
        };
        if self.num_envs == 0 || self.rollout_steps == 0 || self.epochs == 0 {
            return bad("num_envs/rollout_steps/epochs", "expected positive counts");
        }
        if self.minibatches == 0
            || !(self.num_envs * self.rollout_steps).is_multiple_of(self.minibatches)
        {
            return bad("minibatches", "must divide num_envs × rollout_steps");
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad("gamma", "γ and λ must lie in [0, 1]");
        }
        if !(self.learning_rate > 0.0) || !(self.init_std > 0.0) || !(self.clip_range > 0.0) {
            return bad(
                "learning_rate",
                "learning_rate, init_std and clip_range must be positive",
            );
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", "expected at least one positive layer width");
        }
        Ok(())
    }
}
