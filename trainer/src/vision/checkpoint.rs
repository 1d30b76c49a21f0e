//! A vision run's checkpoint, so a killed `unidex vision` resumes and ends bit-identical to an
//! uninterrupted run:
//!
//! ```text
//! R/checkpoints/update-000100/
//!     student.safetensors    the student's weights and its Adam state
//!     critic.safetensors     the critic head and its Adam state (with `dagger.value_coef > 0`)
//!     state.json             updates done, the R_t normaliser, the run RNG's position, β flags,
//!                            the open return window
//!     buffer.safetensors     the DAgger buffer (buffer_file.rs)
//!     runner.safetensors     every env's task and actions since its reset (runner_file.rs)
//! ```
//!
//! Written complete-or-absent (a temporary folder renamed into place); the newest two are kept.

use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::dagger::{PendingStep, VisionDagger, VisionDaggerBuffer};
use super::run::VisionRunConfig;
use super::student::VisionActor;
use crate::nn::{load_checkpoint, save_checkpoint};
use crate::ppo::RunningNorm;
use crate::runner::EnvRunner;
use crate::tasks::TaskSet;
use crate::train::run_dir::{commit_folder, numbered_folders, write_atomic, RngState};
use crate::train::runner_file::{load_runner_state, runner_path, save_runner_state};
use crate::{Result, TrainError};

/// Format tag of a vision checkpoint's `state.json`.
pub const VISION_STATE_FORMAT: &str = "unidex-vision-state";
/// Its version; other versions are refused.
pub const VISION_STATE_VERSION: u32 = 2;
/// Complete checkpoints kept.
const KEEP: usize = 2;
const PREFIX: &str = "update-";

/// The non-tensor part of a vision checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VisionState {
    /// [`VISION_STATE_FORMAT`].
    pub format: String,
    /// [`VISION_STATE_VERSION`].
    pub version: u32,
    /// DAgger updates done.
    pub update: usize,
    /// The student's R_t normaliser.
    pub norm: RunningNorm,
    /// The run RNG.
    pub rng: RngState,
    /// Whether each env's current episode executes the teacher's actions.
    pub teacher_acts: Vec<bool>,
    /// The open return window of the value term (empty without a critic).
    pub pending: Vec<PendingStep>,
}

fn checkpoints(out: &Path) -> PathBuf {
    out.join("checkpoints")
}

/// Everything a vision run carries from one update to the next.
pub struct VisionProgress<'a> {
    /// The student (weights and normaliser).
    pub student: &'a mut VisionActor,
    /// The learner (buffer, Adam, β flags).
    pub dagger: &'a mut VisionDagger,
    /// The envs.
    pub runner: &'a mut EnvRunner,
    /// The run RNG.
    pub rng: &'a mut ChaCha8Rng,
}

/// Writes the checkpoint after `update` updates into `out/checkpoints/`.
pub fn save_vision_checkpoint(
    out: &Path,
    update: usize,
    at: &VisionProgress<'_>,
    cfg: &VisionRunConfig,
) -> Result<PathBuf> {
    let state = VisionState {
        format: VISION_STATE_FORMAT.into(),
        version: VISION_STATE_VERSION,
        update,
        norm: at.student.norm.clone(),
        rng: RngState::of(at.rng),
        teacher_acts: at.dagger.teacher_acts.clone(),
        pending: at.dagger.pending.clone(),
    };
    let name = format!("{PREFIX}{update:06}");
    commit_folder(&checkpoints(out), &name, KEEP, &|tmp| {
        save_checkpoint(
            &tmp.join("student.safetensors"),
            &*at.student,
            Some(&at.dagger.adam),
            cfg,
            cfg.threads,
        )?;
        if let Some((critic, adam)) = &at.dagger.critic {
            save_checkpoint(
                &tmp.join("critic.safetensors"),
                critic,
                Some(adam),
                cfg,
                cfg.threads,
            )?;
        }
        let json = serde_json::to_vec_pretty(&state).expect("state serialises");
        write_atomic(&tmp.join("state.json"), &json)?;
        at.dagger.buffer.save(&tmp.join("buffer.safetensors"))?;
        save_runner_state(&runner_path(tmp), at.runner.state())
    })
}

/// Loads the newest checkpoint of `out`, if any, into `at` (the runner rebuilt on the tasks of
/// `set`); returns the updates it had done.
pub fn restore_vision_checkpoint(
    out: &Path,
    at: &mut VisionProgress<'_>,
    set: &TaskSet,
    cfg: &VisionRunConfig,
) -> Result<Option<usize>> {
    let Some(&update) = numbered_folders(&checkpoints(out), PREFIX)?.last() else {
        return Ok(None);
    };
    let dir = checkpoints(out).join(format!("{PREFIX}{update:06}"));
    load_checkpoint(
        &dir.join("student.safetensors"),
        at.student,
        Some(&mut at.dagger.adam),
    )?;
    if let Some((critic, adam)) = at.dagger.critic.as_mut() {
        load_checkpoint(&dir.join("critic.safetensors"), critic, Some(adam))?;
    }
    let sp = dir.join("state.json");
    let bytes = std::fs::read(&sp).map_err(|source| TrainError::Io {
        path: sp.clone(),
        source,
    })?;
    let bad = |message: String| TrainError::RunDir {
        path: sp.clone(),
        message,
    };
    let state: VisionState = serde_json::from_slice(&bytes)
        .map_err(|e| bad(format!("not a valid vision state: {e}")))?;
    if state.format != VISION_STATE_FORMAT || state.version != VISION_STATE_VERSION {
        return Err(bad(format!(
            "format {:?} version {}, this build reads {VISION_STATE_FORMAT:?} version \
             {VISION_STATE_VERSION}",
            state.format, state.version
        )));
    }
    if state.update != update
        || state.norm.mean.len() != at.student.norm.mean.len()
        || state.norm.var.len() != at.student.norm.var.len()
        || state.teacher_acts.len() != at.runner.len()
        || state.pending.len() > at.dagger.cfg.gae_horizon
        || state.pending.iter().any(|p| {
            [p.seqs.len(), p.values.len(), p.rewards.len(), p.dones.len()]
                .iter()
                .any(|&l| l != at.runner.len())
        })
    {
        return Err(bad(format!(
            "update {} in folder {update}, a normaliser of {} features (the student reads {}) \
             , {} β flags for {} envs and an open return window of {} steps (at most \
             dagger.gae_horizon = {}, one value per env each)",
            state.update,
            state.norm.mean.len(),
            at.student.norm.mean.len(),
            state.teacher_acts.len(),
            at.runner.len(),
            state.pending.len(),
            at.dagger.cfg.gae_horizon
        )));
    }
    at.student.norm = state.norm;
    at.dagger.teacher_acts = state.teacher_acts;
    at.dagger.pending = state.pending;
    *at.rng = state.rng.restore(&sp)?;
    let p = &cfg.student.points;
    at.dagger.buffer = VisionDaggerBuffer::load(
        &dir.join("buffer.safetensors"),
        cfg.dagger.buffer.max(1),
        [p.robot_points, p.object_points, p.scene_points],
    )?;
    let rp = runner_path(&dir);
    at.runner
        .restore(load_runner_state(&rp)?, set)
        .map_err(|e| TrainError::CheckpointMismatch {
            path: rp,
            what: e.to_string(),
        })?;
    Ok(Some(update))
}
