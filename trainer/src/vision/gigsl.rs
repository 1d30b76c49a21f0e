//! Vision GiGSL (UniDexGrasp++ Algorithm 3 lines 12-19, appendix B.2): from the vision generalist
//! VG_i, one specialist VS_i per GeoCluster fine-tuned by PPO with the backbone frozen on its
//! cluster's tasks, then VG_{i+1} distilled from the specialists by eq. 1's DAgger (each state
//! labelled by the specialist of its task's cluster, the student continuing from VG_i, its critic
//! included); cycles stop when the generalist's training success gains less than
//! [`VisionGigslConfig::saturation`].
//!
//! The clusters are the teacher pipeline's own (its clustering stage's `assignment.json`), so the
//! vision cycle splits the tasks as the state GiGSL that made the teacher did.
//!
//! Files, per cycle `i` (1-based), each folder a finished *piece*:
//!
//! ```text
//! R/gigsl/cycle-i/specialist-NN/   student.safetensors, critic.safetensors, student_norm.json,
//!                                  metrics.jsonl, rng.json
//! R/gigsl/cycle-i/generalist/      the same; metrics.jsonl holds the distillation's updates
//! ```
//!
//! `rng.json` (the run RNG's position after the piece) is written last: a killed run, run again,
//! loads every finished piece and its RNG position and recomputes the first unfinished one from its
//! start, so it ends bit-identical to an uninterrupted run (no checkpoints inside a piece).

use std::path::Path;
use std::sync::Arc;

use faer::Par;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::hand::HandModel;
use unidex_sim::EnvConfig;

use super::critic::VisionCritic;
use super::dagger::{VisionDagger, VisionTeacher};
use super::distill_loop::save_atomic;
use super::finetune::{finetune_vision, VisionFinetuneConfig};
use super::run::VisionRunConfig;
use super::saved::{read_student, PIECE_DONE};
use super::student::VisionActor;
use crate::nn::load_checkpoint;
use crate::pipeline::{load_assignment, stages_dir, subset};
use crate::runner::EnvRunner;
use crate::tasks::TaskSet;
use crate::train::run_dir::{write_atomic, RngState};
use crate::train::Progress;
use crate::{Result, TrainError};

/// `[gigsl]` of a vision config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionGigslConfig {
    /// Cycles at most; 0 (the default) runs none.
    pub cycles: usize,
    /// Each specialist's PPO fine-tuning (backbone frozen) on its cluster's tasks.
    pub specialist: VisionFinetuneConfig,
    /// DAgger updates of each distillation into VG_{i+1} (the `[dagger]` settings, `beta` 0).
    /// Default 300.
    pub distill_updates: usize,
    /// A cycle whose generalist gains less than this on the training split (mean action, the
    /// evaluation's episodes) ends the loop (Algorithm 3's stopping rule). Default 0.005.
    pub saturation: f64,
}

impl Default for VisionGigslConfig {
    fn default() -> Self {
        VisionGigslConfig {
            cycles: 0,
            specialist: VisionFinetuneConfig {
                iterations: 100,
                ..VisionFinetuneConfig::default()
            },
            distill_updates: 300,
            saturation: 0.005,
        }
    }
}

/// One cycle's generalist.
pub struct VisionGeneralist {
    /// `VG_{i+1}`, `i` the cycle.
    pub name: String,
    /// Its policy.
    pub student: VisionActor,
    /// Its critic head.
    pub critic: VisionCritic,
    /// Its success on the training split's evaluation episodes.
    pub train_success: f64,
}

/// The cluster of every training task, from the clustering stage of the pipeline `teacher`.
pub fn teacher_assignment(teacher: &Path, tasks: usize) -> Result<Vec<usize>> {
    let stages = stages_dir(teacher);
    let dir = std::fs::read_dir(&stages)
        .ok()
        .and_then(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .find(|p| p.to_string_lossy().ends_with("-clustering"))
        })
        .ok_or_else(|| TrainError::RunDir {
            path: teacher.to_path_buf(),
            message: "[gigsl] needs the teacher to be a pipeline run (unidex train with \
                      [pipeline]): no stages/NNN-clustering folder holds its GeoClusters"
                .into(),
        })?;
    load_assignment(&dir, tasks, usize::MAX)
}

/// Writes a finished piece into `dir`: its files ([`write_student_files`]), and last the position
/// of `rng` as `rng.json`, atomically.
pub(super) fn save_piece(
    dir: &Path,
    student: &VisionActor,
    critic: &VisionCritic,
    lines: &[serde_json::Value],
    rng: &ChaCha8Rng,
    cfg: &VisionRunConfig,
) -> Result<()> {
    write_student_files(dir, student, critic, lines, cfg)?;
    let state = serde_json::to_vec(&RngState::of(rng)).expect("rng state serialises");
    write_atomic(&dir.join(PIECE_DONE), &state)
}

/// Writes `student` and `critic` (no optimiser state), the student's normaliser and `lines` as
/// `metrics.jsonl` into `dir` (created), each atomically: a fine-tuned student's folder (a piece of
/// `unidex vision`, a vision specialist stage of a pipeline).
pub(crate) fn write_student_files(
    dir: &Path,
    student: &VisionActor,
    critic: &VisionCritic,
    lines: &[serde_json::Value],
    cfg: &VisionRunConfig,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| TrainError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    save_atomic(&dir.join("student.safetensors"), student, None, cfg)?;
    save_atomic(&dir.join("critic.safetensors"), critic, None, cfg)?;
    let norm = serde_json::to_vec(&student.norm).expect("normaliser serialises");
    write_atomic(&dir.join("student_norm.json"), &norm)?;
    let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
    write_atomic(&dir.join("metrics.jsonl"), text.as_bytes())
}

/// Loads the piece of `dir` into `student` and `critic` and moves `rng` to its position, if the
/// piece finished (its `rng.json` exists); false otherwise. Errors name the file.
pub(super) fn load_piece(
    dir: &Path,
    student: &mut VisionActor,
    critic: &mut VisionCritic,
    rng: &mut ChaCha8Rng,
) -> Result<bool> {
    let done = dir.join(PIECE_DONE);
    if !done.exists() {
        return Ok(false);
    }
    read_student(dir, student)?;
    load_checkpoint(&dir.join("critic.safetensors"), critic, None)?;
    let bytes = std::fs::read(&done).map_err(|source| TrainError::Io {
        path: done.clone(),
        source,
    })?;
    let state: RngState = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
        path: done.clone(),
        message: format!("not a valid file of a finished piece: {e}"),
    })?;
    *rng = state.restore(&done)?;
    Ok(true)
}

/// Runs up to `cfg.gigsl.cycles` vision GiGSL cycles from `vg` (VG_1, with `critic`, its training
/// success `vg_success`) into `out/gigsl/`; `train_success` evaluates a generalist on the training
/// split. Returns every cycle's generalist, in order.
#[allow(clippy::too_many_arguments)]
pub fn vision_gigsl(
    vg: &VisionActor,
    critic: &VisionCritic,
    vg_success: f64,
    cfg: &VisionRunConfig,
    env: &EnvConfig,
    model: Arc<HandModel>,
    train: &TaskSet,
    assignment: &[usize],
    out: &Path,
    rng: &mut ChaCha8Rng,
    par: Par,
    progress: &mut dyn Progress,
    train_success: &mut dyn FnMut(&mut VisionActor) -> Result<f64>,
) -> Result<Vec<VisionGeneralist>> {
    let g = &cfg.gigsl;
    let clusters = assignment.iter().max().map_or(0, |&c| c + 1);
    let (mut current, mut current_critic, mut best) = (vg.clone(), critic.clone(), vg_success);
    let mut made = Vec::new();
    for cycle in 1..=g.cycles {
        let dir = out.join("gigsl").join(format!("cycle-{cycle}"));
        let mut specialists = Vec::with_capacity(clusters);
        for c in 0..clusters {
            let ids: Vec<usize> = (0..assignment.len())
                .filter(|&t| assignment[t] == c)
                .collect();
            let mut s = current.clone();
            let mut sc = current_critic.clone();
            let sdir = dir.join(format!("specialist-{c:02}"));
            if ids.is_empty() {
                // An empty cluster keeps VG_i (it labels no state).
            } else if load_piece(&sdir, &mut s, &mut sc, rng)? {
                progress.message(&format!(
                    "vision GiGSL cycle {cycle}: specialist {c} loaded from {}",
                    sdir.display()
                ));
            } else {
                progress.message(&format!(
                    "vision GiGSL cycle {cycle}: specialist {c} on {} tasks",
                    ids.len()
                ));
                let mut r = EnvRunner::new(g.specialist.ppo.num_envs, env, model.clone());
                let lines = finetune_vision(
                    &mut s,
                    &mut sc,
                    &g.specialist,
                    &mut r,
                    &subset(train, &ids),
                    &cfg.render,
                    rng,
                    par,
                    progress,
                )?;
                save_piece(&sdir, &s, &sc, &lines, rng, cfg)?;
            }
            specialists.push(s);
        }
        let gdir = dir.join("generalist");
        let mut student = current.clone();
        let mut next_critic = current_critic.clone();
        if load_piece(&gdir, &mut student, &mut next_critic, rng)? {
            progress.message(&format!(
                "vision GiGSL cycle {cycle}: VG_{} loaded from {}",
                cycle + 1,
                gdir.display()
            ));
        } else {
            progress.message(&format!(
                "vision GiGSL cycle {cycle}: distilling VG_{}",
                cycle + 1
            ));
            let mut dagger = VisionDagger::new(
                cfg.dagger.clone(),
                cfg.render.clone(),
                cfg.num_envs,
                (cfg.dagger.value_coef > 0.0).then(|| current_critic.clone()),
            );
            let mut runner = EnvRunner::new(cfg.num_envs, env, model.clone());
            let mut teacher = VisionTeacher::Specialists {
                policies: &mut specialists,
                cluster_of: assignment,
            };
            let mut lines = Vec::with_capacity(g.distill_updates);
            for u in 0..g.distill_updates {
                let st = dagger.update(&mut student, &mut teacher, &mut runner, train, rng, par)?;
                lines.push(st.metrics_line(u + 1, cfg.num_envs, cfg.dagger.rollout_steps));
            }
            if let Some((c, _)) = dagger.critic {
                next_critic = c;
            }
            save_piece(&gdir, &student, &next_critic, &lines, rng, cfg)?;
        }
        let success = train_success(&mut student)?;
        progress.message(&format!(
            "vision GiGSL cycle {cycle}: VG_{} {:.3} on the training split (VG_{} {:.3})",
            cycle + 1,
            success,
            cycle,
            best
        ));
        made.push(VisionGeneralist {
            name: format!("VG_{}", cycle + 1),
            student: student.clone(),
            critic: next_critic.clone(),
            train_success: success,
        });
        let gain = success - best;
        (current, current_critic, best) = (student, next_critic, success);
        if gain < g.saturation {
            break;
        }
    }
    Ok(made)
}
