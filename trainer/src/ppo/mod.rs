//! PPO pieces that do not depend on the networks: configuration, GAE and the
//! running observation normaliser.

mod config;
mod gae;
mod normalizer;

pub use config::PpoConfig;
pub use gae::gae;
pub use normalizer::RunningNorm;
