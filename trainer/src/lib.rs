//! unidex-trainer: networks, PPO, distillation and export.
//!
//! This crate is being filled in by the trainer issues; what is here today is the
//! network-independent part of PPO (Table 5 configuration, GAE, observation normaliser).

// `!(x > 0.0)` is deliberate: it rejects NaN as well as non-positive values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod error;
pub mod ppo;

pub use error::{Result, TrainError};
