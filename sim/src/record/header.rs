//! The metadata that makes an episode log self-contained.

use serde::{Deserialize, Serialize};

use crate::config::EnvConfig;
use crate::objects::ObjectShape;
use crate::observation::{ACTION_DIM, OBS_DIM};
use crate::task::Task;
use crate::tasks::fpm::{FpmEnvConfig, FpmPose, FPM_ACTION_DIM, FPM_OBS_DIM};

/// Version of the log layout; a reader refuses other versions.
pub const LOG_FORMAT_VERSION: u32 = 1;

/// Everything needed to re-simulate an episode.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeHeader {
    /// [`LOG_FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// Environment configuration (as TOML text).
    pub config_toml: String,
    /// Episode seed.
    pub seed: u64,
    /// Task (object index and drop rotation) of a grasp episode; `null` for an FPM episode, which
    /// is placed from `seed` alone.
    pub task: Option<Task>,
    /// Object name.
    pub object_name: String,
    /// Object category.
    pub object_category: String,
    /// Object shape description.
    pub object_shape: ObjectShape,
    /// Object mass (kg).
    pub object_mass: f32,
    /// Object friction.
    pub object_friction: f32,
    /// sha256 (hex) of the object description.
    pub object_hash: String,
    /// sha256 (hex) of the hand URDF text.
    pub urdf_hash: String,
    /// Which policy produced the actions (free text, e.g. `scripted`).
    pub policy: String,
    /// Set for an episode of the FPM task (`config_toml` then holds an `FpmEnvConfig`); absent
    /// for a grasp episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fpm: Option<FpmEpisode>,
}

/// What an FPM episode's header adds: the goal and the arm it ran on.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FpmEpisode {
    /// The goal (object pose in the palm frame, finger joints).
    pub goal: FpmPose,
    /// sha256 (hex) of the arm URDF text.
    pub arm_urdf_hash: String,
}

impl EpisodeHeader {
    /// Parses the embedded config of a grasp episode.
    pub fn config(&self) -> crate::Result<EnvConfig> {
        EnvConfig::from_toml_str(&self.config_toml, "episode log metadata `config_toml`")
    }

    /// Parses the embedded config of an FPM episode.
    pub fn fpm_config(&self) -> crate::Result<FpmEnvConfig> {
        let cfg: FpmEnvConfig =
            toml::from_str(&self.config_toml).map_err(|e| crate::SimError::Config {
                source_name: "episode log metadata".into(),
                field: "config_toml".into(),
                message: e.to_string(),
            })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The (observation, action) sizes of the episode's task.
    pub fn dims(&self) -> (usize, usize) {
        match self.fpm {
            Some(_) => (FPM_OBS_DIM, FPM_ACTION_DIM),
            None => (OBS_DIM, ACTION_DIM),
        }
    }
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
