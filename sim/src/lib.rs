//! unidex-sim: the UniDexGrasp++ tabletop grasping environment on rapier3d.
//!
//! One rapier world per environment, built with `enhanced-determinism`; a batched
//! [`VecEnv`] steps many worlds in parallel with results independent of the thread
//! count; episodes are recorded to MCAP and replayed bit-exactly.

// `!(x > 0.0)` is deliberate throughout: it rejects NaN as well as non-positive values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod arm;
mod error;
pub mod hand;
pub mod objects;
pub mod record;
pub mod world;

pub use error::{Result, SimError};
pub mod config;
pub mod config_toml;
pub mod probe;
pub mod rollout;
pub mod task;
pub mod tasks;
// The grasp task's modules under their paths from before `tasks/` (one module per task).
pub use tasks::grasp::{env, observation, reward, scripted};
pub mod vec_env;
pub mod vision;
pub mod wrench;

pub use config::EnvConfig;
pub use env::{GraspEnv, StepResult};
pub use task::{Task, TaskObject};
pub use vec_env::VecEnv;
pub use vision::{
    render_point_cloud, CameraConfig, CameraRig, PointCloud, PointLabel, VisionConfig,
    VisionScratch,
};
