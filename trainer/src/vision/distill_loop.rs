//! The cross-modal DAgger loop of one vision distillation into a folder (`unidex vision`'s VG_1,
//! and the vision stages of a pipeline: VG_1 and every VG_{i+1}): `updates` updates with
//! `metrics.jsonl` and a checkpoint every `checkpoint_every` updates (checkpoint.rs), resumed from
//! the newest one, then the final student, critic and normaliser.
//!
//! ```text
//! OUT/metrics.jsonl        one line per update: loss, episodes ended, the student's success
//! OUT/checkpoints/update-NNNNNN/
//! OUT/student.safetensors  the final student (weights, Adam state, config)
//! OUT/student_norm.json    its R_t normaliser
//! OUT/critic.safetensors   its critic head (absent with dagger.value_coef = 0)
//! ```

use std::path::Path;

use faer::Par;

use super::checkpoint::{restore_vision_checkpoint, save_vision_checkpoint, VisionProgress};
use super::dagger::{VisionDagger, VisionTeacher};
use super::run::VisionRunConfig;
use super::student::VisionActor;
use crate::nn::{save_checkpoint, Parameters};
use crate::tasks::TaskSet;
use crate::train::run_dir::write_atomic;
use crate::train::Progress;
use crate::{Result, TrainError};

/// Continues the distillation in `out` from its newest checkpoint (or from `at` as given) to
/// `updates` updates, `teacher` labelling every visited state of `train`. Returns the metrics
/// lines (all updates') when all ran; `None` when `stop(u)` asked to stop after update `u` (a
/// killed run, as the tests simulate: its folder holds what a resumed call continues from,
/// bit-identically).
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_updates(
    cfg: &VisionRunConfig,
    updates: usize,
    out: &Path,
    at: &mut VisionProgress,
    teacher: &mut VisionTeacher,
    train: &TaskSet,
    progress: &mut dyn Progress,
    par: Par,
    stop: &dyn Fn(usize) -> bool,
) -> Result<Option<String>> {
    let done = restore_vision_checkpoint(out, at, train, cfg)?.unwrap_or(0);
    // The metrics lines of the updates the checkpoint holds (lines are written before it).
    let mut metrics = String::new();
    let mp = out.join("metrics.jsonl");
    if done > 0 && mp.exists() {
        let text = std::fs::read_to_string(&mp).map_err(|source| TrainError::Io {
            path: mp.clone(),
            source,
        })?;
        for line in text.lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap_or_default();
            if v["update"].as_u64().is_some_and(|u| u as usize <= done) {
                metrics.push_str(line);
                metrics.push('\n');
            }
        }
        progress.message(&format!("resumed at update {done}"));
    }
    progress.start(done, updates);
    for u in done..updates {
        let st = at
            .dagger
            .update(at.student, teacher, at.runner, train, at.rng, par)?;
        let line = st.metrics_line(u + 1, cfg.num_envs, cfg.dagger.rollout_steps);
        metrics.push_str(&line.to_string());
        metrics.push('\n');
        let at_checkpoint = (u + 1) % cfg.checkpoint_every == 0;
        if (u + 1) % 50 == 0 || u + 1 == updates || at_checkpoint {
            write_atomic(&mp, metrics.as_bytes())?;
            progress.message(&format!("update {} · loss {:.5}", u + 1, st.loss));
        }
        if at_checkpoint && u + 1 < updates {
            save_vision_checkpoint(out, u + 1, at, cfg)?;
        }
        if u + 1 < updates && stop(u + 1) {
            write_atomic(&mp, metrics.as_bytes())?;
            return Ok(None);
        }
    }
    Ok(Some(metrics))
}

/// Writes `model` (with its optimiser state when given) as `path`, through a temporary name.
pub(crate) fn save_atomic(
    path: &Path,
    model: &dyn Parameters,
    adam: Option<&crate::nn::Adam>,
    cfg: &VisionRunConfig,
) -> Result<()> {
    let tmp = path.with_extension("safetensors.tmp");
    save_checkpoint(&tmp, model, adam, cfg, cfg.threads)?;
    std::fs::rename(&tmp, path).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes the distilled `student` (with `dagger`'s Adam state), its critic head (when the run
/// trains one) and its normaliser into `out`, each atomically.
pub(crate) fn save_student(
    out: &Path,
    student: &VisionActor,
    dagger: &VisionDagger,
    cfg: &VisionRunConfig,
) -> Result<()> {
    save_atomic(
        &out.join("student.safetensors"),
        student,
        Some(&dagger.adam),
        cfg,
    )?;
    if let Some((critic, adam)) = &dagger.critic {
        save_atomic(&out.join("critic.safetensors"), critic, Some(adam), cfg)?;
    }
    let norm = serde_json::to_vec(&student.norm).expect("normaliser serialises");
    write_atomic(&out.join("student_norm.json"), &norm)
}
