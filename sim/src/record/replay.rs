//! Re-simulates a recorded episode and checks every step's state hash bit-exactly.

use std::path::Path;
use std::sync::Arc;

use super::header::hex;
use super::reader::EpisodeLog;
use crate::config::asset_path;
use crate::env::GraspEnv;
use crate::error::{Result, SimError};
use crate::hand::HandModel;
use crate::task::TaskObject;

/// Outcome of a successful replay.
#[derive(Clone, Debug)]
pub struct ReplayReport {
    /// Steps verified.
    pub steps: usize,
    /// Final state hash (hex).
    pub final_hash: String,
}

/// Replays `path`: rebuilds the env from the logged config, task and object,
/// applies the logged actions and compares each state hash. The first mismatch
/// is [`SimError::ReplayDiverged`] naming the step.
pub fn replay(path: &Path) -> Result<ReplayReport> {
    let log = EpisodeLog::read(path)?;
    let h = &log.header;
    let cfg = h.config()?;
    let urdf = asset_path(&cfg.hand_urdf);
    let urdf_text = std::fs::read_to_string(&urdf).map_err(|e| SimError::io(&urdf, e))?;
    use sha2::Digest;
    let urdf_hash = hex(&sha2::Sha256::digest(urdf_text.as_bytes()));
    if urdf_hash != h.urdf_hash {
        return Err(SimError::ReplayDiverged {
            path: path.into(),
            step: 0,
            message: format!(
                "hand URDF {} changed since recording (sha256 {urdf_hash}, log {})",
                urdf.display(),
                h.urdf_hash
            ),
        });
    }
    let model = Arc::new(HandModel::from_urdf_str(&urdf_text, &urdf)?);
    let object = TaskObject::new(
        &h.object_name,
        &h.object_category,
        h.object_shape.clone(),
        h.object_mass,
        h.object_friction,
    )?;
    let mut env = GraspEnv::new(cfg, model);
    env.reset(h.task, &object);
    let diverged = |step: usize, got: String, want: &str| SimError::ReplayDiverged {
        path: path.into(),
        step,
        message: format!("state hash {got} != recorded {want}"),
    };
    let got = hex(&env.state_hash());
    if got != log.initial_hash {
        return Err(diverged(0, got, &log.initial_hash));
    }
    for s in &log.steps {
        env.step(&s.action)?;
        let got = hex(&env.state_hash());
        if got != s.hash {
            return Err(diverged(s.step, got, &s.hash));
        }
    }
    Ok(ReplayReport {
        steps: log.steps.len(),
        final_hash: hex(&env.state_hash()),
    })
}
