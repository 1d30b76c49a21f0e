//! unidex-trainer: networks, PPO, distillation and export.
//!
//! This crate is being filled in by the trainer issues. Today: [`nn`] holds the network
//! layers on faer (Linear, ELU, LayerNorm, MLP, PointNet, attention, attention pooling),
//! the Adam optimiser and safetensors checkpoints; [`ppo`] holds the network-independent
//! part of PPO (Table 5 configuration, GAE, the observation normaliser).

// `!(x > 0.0)` is deliberate: it rejects NaN as well as non-positive values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod error;
pub mod nn;
pub mod ppo;

pub use error::{Result, TrainError};
