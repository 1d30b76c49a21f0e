//! unidex-trainer: networks, PPO, distillation and export.
//!
//! This crate is being filled in by the trainer issues; [`nn`] holds the network layers (Linear, ELU,
//! LayerNorm, MLP, PointNet, attention), the Adam optimiser and safetensors checkpoints.

mod error;
pub mod nn;

pub use error::{Result, TrainError};
