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

mod foxglove;
mod header;
mod reader;
mod record_fields;
mod replay;
mod scan;
mod writer;

pub use header::{EpisodeHeader, LOG_FORMAT_VERSION};
pub use reader::{EpisodeLog, LoggedStep};
pub use replay::{replay, ReplayReport};
pub use writer::{header_for, EpisodeRecorder};
