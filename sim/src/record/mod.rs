//! MCAP episode logs: record a rollout, read it back, replay it bit-exactly.
//!
//! Channels (JSON messages with JSON schemas, so Foxglove can plot and show them):
//! - `/unidex/action`: `{step, action[24]}`, the clipped action applied at `step`.
//! - `/unidex/observation`: `{step, obs[273]}`, the observation after the step.
//! - `/unidex/reward`: `{step, reach, lift, moving, grip, action_rate, total, success}` (eqs. 6-9; `grip` is
//!   the released reward's optional closure term, 0 unless `reward.released.w_grip` is set;
//!   `action_rate` the optional action-rate penalty, 0 unless `reward.w_action_rate` is set).
//! - `/unidex/state_hash`: `{step, hash}`, sha256 of the full body state (hex).
//! - `/tf` (`foxglove.FrameTransforms`): the pose of every hand body and the object.
//! - `/scene` (`foxglove.SceneUpdate`, once): hand shapes and object, locked to those frames.
//! - `/unidex/points` (`foxglove.PointCloud`, optional, see
//!   [`EpisodeRecorder::record_points`]): the valid points of P_t, fields x, y, z, label.
//!
//! The metadata record `unidex.episode` holds the [`EpisodeHeader`]: format version,
//! env config, seed, task, object description and the hand URDF hash.
//!
//! An FPM episode (the arm + hand task of `tasks::fpm`) has the same channels with its own sizes
//! (`action[26]`, `obs[208]`), `/unidex/reward` = `{step, position_error, rotation_error,
//! joint_error, normalized[3], scale, distance, arm_penalty, total, success}` (eqs. 2-8), a second
//! `/scene` message with the goal (`goal/object`, `goal/hand/BODY`: the object at its goal pose
//! and the hand at the goal's finger angles, translucent, in the palm frame), and [`FpmEpisode`] in its header (the goal, the arm URDF hash; `config_toml` an
//! `FpmEnvConfig`).

mod foxglove;
mod header;
mod reader;
mod record_fields;
mod replay;
mod scan;
mod writer;

pub use header::{EpisodeHeader, FpmEpisode, LOG_FORMAT_VERSION};
pub use reader::{EpisodeLog, LoggedStep};
pub use replay::{replay, ReplayReport};
pub use writer::{fpm_header_for, header_for, EpisodeRecorder};

use crate::hand::HandModel;
use crate::world::GraspWorld;

/// What the recorder needs of a task's env: the grasp task's [`crate::GraspEnv`] and the FPM
/// task's [`crate::tasks::fpm::FpmEnv`] (both a hand in a [`GraspWorld`]).
pub trait RecordedEnv {
    /// Control rate (Hz): the log's clock is `steps / control_hz`.
    fn control_hz(&self) -> f32;
    /// Control steps since the reset.
    fn steps(&self) -> usize;
    /// sha256 of the full state, what replay compares.
    fn state_hash(&self) -> [u8; 32];
    /// The hand model (body names and shapes for `/scene` and `/tf`).
    fn model(&self) -> &HandModel;
    /// The world (`None` before the first reset).
    fn world(&self) -> Option<&GraspWorld>;
}

/// Both envs have inherent methods of these names; the trait forwards to them.
macro_rules! recorded_env {
    ($env:ty, $model:ident) => {
        impl RecordedEnv for $env {
            fn control_hz(&self) -> f32 {
                self.config().control_hz
            }
            fn steps(&self) -> usize {
                self.steps()
            }
            fn state_hash(&self) -> [u8; 32] {
                self.state_hash()
            }
            fn model(&self) -> &HandModel {
                self.$model()
            }
            fn world(&self) -> Option<&GraspWorld> {
                self.world()
            }
        }
    };
}

recorded_env!(crate::GraspEnv, model);
recorded_env!(crate::tasks::fpm::FpmEnv, hand);
