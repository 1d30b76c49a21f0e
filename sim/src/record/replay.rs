//! Re-simulates a recorded episode and checks every step's state hash bit-exactly.

use std::path::Path;
use std::sync::Arc;

use super::header::hex;
use super::reader::EpisodeLog;
use super::RecordedEnv;
use crate::arm::ArmModel;
use crate::config::asset_path;
use crate::env::GraspEnv;
use crate::error::{Result, SimError};
use crate::hand::HandModel;
use crate::task::TaskObject;
use crate::tasks::fpm::FpmEnv;

/// Outcome of a successful replay.
#[derive(Clone, Debug)]
pub struct ReplayReport {
    /// Steps verified.
    pub steps: usize,
    /// Final state hash (hex).
    pub final_hash: String,
}

/// Replays `path`: rebuilds the env from the logged config, task (or, for an FPM episode, goal
/// and seed) and object, applies the logged actions and compares each state hash. The first mismatch
/// is [`SimError::ReplayDiverged`] naming the step.
pub fn replay(path: &Path) -> Result<ReplayReport> {
    let log = EpisodeLog::read(path)?;
    let h = &log.header;
    let object = TaskObject::new(
        &h.object_name,
        &h.object_category,
        h.object_shape.clone(),
        h.object_mass,
        h.object_friction,
    )?;
    match &h.fpm {
        None => {
            let cfg = h.config()?;
            let (text, urdf) = checked_urdf(path, &cfg.hand_urdf, &h.urdf_hash, "hand")?;
            let task = h.task.ok_or_else(|| SimError::ReplayDiverged {
                path: path.into(),
                step: 0,
                message: "a grasp episode's header lacks its `task`".into(),
            })?;
            let model = Arc::new(HandModel::from_urdf_str(&text, &urdf)?);
            let mut env = GraspEnv::new(cfg, model);
            env.reset(task, &object);
            check_steps(path, &log, &mut env, |e, a| e.step(a).map(|_| ()))
        }
        Some(fpm) => {
            let cfg = h.fpm_config()?;
            let (text, urdf) = checked_urdf(path, &cfg.hand_urdf, &h.urdf_hash, "hand")?;
            let hand = Arc::new(HandModel::from_urdf_str(&text, &urdf)?);
            let (text, urdf) = checked_urdf(path, &cfg.arm_urdf, &fpm.arm_urdf_hash, "arm")?;
            let arm = Arc::new(ArmModel::from_urdf_str(&text, &urdf)?);
            let mut env = FpmEnv::new(cfg, hand, arm)?;
            env.reset(&object, fpm.goal, h.seed);
            check_steps(path, &log, &mut env, |e, a| e.step(a).map(|_| ()))
        }
    }
}

/// The text and path of the URDF `name` (an asset path), checked against the log's sha256.
fn checked_urdf(
    log: &Path,
    name: &Path,
    recorded: &str,
    what: &str,
) -> Result<(String, std::path::PathBuf)> {
    let urdf = asset_path(name);
    let text = std::fs::read_to_string(&urdf).map_err(|e| SimError::io(&urdf, e))?;
    use sha2::Digest;
    let hash = hex(&sha2::Sha256::digest(text.as_bytes()));
    if hash != recorded {
        return Err(SimError::ReplayDiverged {
            path: log.into(),
            step: 0,
            message: format!(
                "{what} URDF {} changed since recording (sha256 {hash}, log {recorded})",
                urdf.display()
            ),
        });
    }
    Ok((text, urdf))
}

/// Applies the logged actions to `env` (reset as recorded) and compares every state hash.
fn check_steps<E: RecordedEnv>(
    path: &Path,
    log: &EpisodeLog,
    env: &mut E,
    step: impl Fn(&mut E, &[f32]) -> Result<()>,
) -> Result<ReplayReport> {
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
        step(env, &s.action)?;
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
