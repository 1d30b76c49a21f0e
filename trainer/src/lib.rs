//! unidex-trainer: networks, PPO, training runs, evaluation and export.
//!
//! [`nn`] holds the network layers on faer (Linear, ELU, LayerNorm, MLP, PointNet, attention,
//! attention pooling), Adam and safetensors checkpoints; [`ppo`] the PPO algorithm (Table 5 of
//! UniDexGrasp++); [`runner`] runs policies in batched envs; [`train`] is `unidex train` (config, run
//! folder, checkpoints, resume); [`export`] writes the runtime's int8 policy blob; [`cluster`] is K-Means
//! and GeoClustering (sec. 4.2); [`pipeline`] the state-based GiGSL pipeline (Algorithm 3).

// `!(x > 0.0)` is deliberate: it rejects NaN as well as non-positive values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Index-parallel numeric loops over several arrays read better with an index.
#![allow(clippy::needless_range_loop)]

pub mod cluster;
pub mod curriculum;
pub mod diffusion;
pub mod distill;
mod error;
pub mod export;
pub mod fpm;
pub mod geometry;
pub mod nn;
pub mod pipeline;
pub mod plot;
pub mod ppo;
pub mod report;
pub mod runner;
pub mod runtime_policy;
mod safetensors_bytes;
pub mod sil;
pub mod sil_bridge;
pub mod tasks;
pub mod train;
pub mod vision;

pub use error::{Result, TrainError};
