//! The metadata that makes an episode log self-contained.

use serde::{Deserialize, Serialize};

use crate::config::EnvConfig;
use crate::objects::ObjectShape;
use crate::task::Task;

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
    /// Task (object index and drop rotation).
    pub task: Task,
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
}

impl EpisodeHeader {
    /// Parses the embedded config.
    pub fn config(&self) -> crate::Result<EnvConfig> {
        EnvConfig::from_toml_str(&self.config_toml, "episode log metadata `config_toml`")
    }
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
