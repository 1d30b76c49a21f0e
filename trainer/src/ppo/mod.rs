//! PPO (UniDexGrasp++ sec. 4.1, Table 5): configuration, GAE, the observation normaliser, the
//! Gaussian actor-critic, rollout storage and the clipped-surrogate update.

mod actor_critic;
mod buffer;
mod config;
mod gae;
mod lr_floor;
mod normalizer;
mod update;

pub use actor_critic::{gaussian_kl, gaussian_log_prob, ActorCritic, LN_SQRT_2PI, ROOT_CHANNELS};
pub use buffer::RolloutBuffer;
pub use config::{PpoConfig, MAX_BATCH};
pub use gae::gae;
pub use lr_floor::LrFloor;
pub use normalizer::RunningNorm;
pub use update::{
    minibatch_kl, minibatch_loss_and_grad, permutation, ppo_update, MinibatchLoss, UpdateStats,
};
