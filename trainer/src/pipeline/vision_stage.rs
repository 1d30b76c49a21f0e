//! The vision stages of a pipeline (`[pipeline.vision]`, UniDexGrasp++ Algorithm 3 lines 12-19):
//! a vision generalist distilled by cross-modal DAgger with eq. 1's critic term ([`distill`]), a
//! vision specialist fine-tuned by PPO with the backbone frozen ([`specialist`]), and a vision
//! generalist's evaluation ([`evaluate`]).
//!
//! Every stage folder holds a student as `unidex vision` writes one (`student.safetensors`,
//! `student_norm.json`, `critic.safetensors`, `metrics.jsonl`; the tensor names of
//! docs/policy-format.md). A distillation checkpoints every `checkpoint_every` updates
//! (`checkpoints/update-NNNNNN/`) and a killed one resumes from the newest, bit-identically; a
//! specialist has no checkpoints inside and a killed one runs again from its start (its random
//! streams come from its own seed, so it ends with the same bits).

use std::path::{Path, PathBuf};

use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::stage_env::{subset, Ran, StageEnv};
use super::vision_config::VisionStagesConfig;
use super::{StageResult, VisionResult, VisionStep};
use crate::runner::EnvRunner;
use crate::tasks::EVAL_SPLITS;
use crate::train::run_dir::write_atomic;
use crate::train::{eval_markdown, fresh_model, Progress, RunDir, SplitResult};
use crate::vision::evaluate::student_actions;
use crate::vision::gigsl::write_student_files;
use crate::vision::saved::read_student;
use crate::vision::{
    finetune_vision, VisionActor, VisionCritic, VisionDagger, VisionRunConfig, VisionTeacher,
};
use crate::{nn, Result};

/// Who labels a vision distillation's states.
pub(crate) enum VisionTeacherDirs<'a> {
    /// The state generalist of this checkpoint folder (VG_1's distillation).
    State(&'a Path),
    /// One vision specialist folder per cluster (`None`: a cluster without tasks, which labels
    /// nothing and keeps VG_i) and the cluster of every training task (VG_{i+1}'s).
    Specialists {
        /// Per cluster index.
        dirs: &'a [Option<PathBuf>],
        /// The cluster of every training task.
        assignment: &'a [usize],
    },
}

/// What a vision distillation distils.
pub(crate) struct VisionDistill<'a> {
    /// The folder of VG_i, the student's starting point (its weights, normaliser and critic;
    /// Adam starts afresh); `None` for VG_1, a fresh student.
    pub init: Option<&'a Path>,
    /// The labels.
    pub teacher: VisionTeacherDirs<'a>,
    /// DAgger updates.
    pub updates: usize,
}

/// The `[pipeline.vision]` section.
fn settings<'a>(env: &StageEnv<'a, '_>) -> &'a VisionStagesConfig {
    env.pipeline()
        .vision
        .as_ref()
        .expect("a vision stage runs with [pipeline.vision]")
}

/// The stage's vision config: the section's settings with the stage's seed and the run's threads.
fn stage_config(env: &StageEnv) -> VisionRunConfig {
    settings(env).run_config(env.seed, env.cfg().threads)
}

/// A fresh critic head for the student of `cfg` (seeded by the stage), as `unidex vision` makes one.
fn fresh_critic(cfg: &VisionRunConfig) -> VisionCritic {
    VisionCritic::new(
        cfg.student.backbone.feature_dim,
        &cfg.student.critic_hidden,
        cfg.seed,
    )
}

/// The student and critic head of the stage folder `dir` (a critic is fresh where the folder has
/// none: a run without eq. 1's value term).
fn load_student(dir: &Path, cfg: &VisionRunConfig) -> Result<(VisionActor, VisionCritic)> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut student = VisionActor::new(&cfg.student, &mut rng)?;
    read_student(dir, &mut student)?;
    let mut critic = fresh_critic(cfg);
    let path = dir.join("critic.safetensors");
    if path.exists() {
        nn::load_checkpoint(&path, &mut critic, None)?;
    }
    Ok((student, critic))
}

/// The newest training success in metrics lines (`success_rate` of a line where episodes ended).
fn last_success<'a>(lines: impl DoubleEndedIterator<Item = &'a serde_json::Value>) -> Option<f64> {
    lines.rev().find_map(|l| l["success_rate"].as_f64())
}

/// Distils a vision generalist into the stage folder, continuing from its newest checkpoint.
pub(crate) fn distill(env: &mut StageEnv, spec: &VisionDistill, par: Par) -> Result<Ran> {
    let cfg = stage_config(env);
    let shared = env.shared;
    let train = &shared.train;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (mut student, critic) = match spec.init {
        None => {
            let s = VisionActor::new(&cfg.student, &mut rng)?;
            (s, fresh_critic(&cfg))
        }
        Some(dir) => load_student(dir, &cfg)?,
    };
    let mut dagger = VisionDagger::new(
        cfg.dagger.clone(),
        cfg.render.clone(),
        cfg.num_envs,
        (cfg.dagger.value_coef > 0.0).then_some(critic),
    );
    let mut runner = EnvRunner::new(cfg.num_envs, &env.cfg().env, shared.model.clone());
    let mut state_teacher;
    let mut specialists: Vec<VisionActor>;
    let mut teacher = match &spec.teacher {
        VisionTeacherDirs::State(policy) => {
            state_teacher = fresh_model(env.cfg()).0;
            RunDir::load_from(policy, &mut state_teacher, None)?;
            VisionTeacher::State(&mut state_teacher)
        }
        VisionTeacherDirs::Specialists { dirs, assignment } => {
            specialists = dirs
                .iter()
                .map(|d| match d {
                    Some(d) => Ok(load_student(d, &cfg)?.0),
                    None => Ok(student.clone()),
                })
                .collect::<Result<_>>()?;
            VisionTeacher::Specialists {
                policies: &mut specialists,
                cluster_of: assignment,
            }
        }
    };
    env.progress.message(&format!(
        "cross-modal DAgger, {} updates of {} envs",
        spec.updates, cfg.num_envs
    ));
    let mut at = crate::vision::checkpoint::VisionProgress {
        student: &mut student,
        dagger: &mut dagger,
        runner: &mut runner,
        rng: &mut rng,
    };
    let (stop_signal, label) = (env.control, env.label.clone());
    let control = |u: usize| stop_signal.should_stop(&label, u);
    let metrics = crate::vision::distill_loop::run_updates(
        &cfg,
        spec.updates,
        &env.dir,
        &mut at,
        &mut teacher,
        train,
        &mut env.progress,
        par,
        &control,
    )?;
    let Some(metrics) = metrics else {
        return Ok(Ran::Stopped);
    };
    crate::vision::distill_loop::save_student(&env.dir, &student, &dagger, &cfg)?;
    let lines: Vec<serde_json::Value> = metrics
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    Ok(Ran::Done(StageResult::Vision(VisionResult {
        step: VisionStep::Distill,
        iterations: spec.updates,
        env_steps: (spec.updates * cfg.num_envs * cfg.dagger.rollout_steps) as u64,
        last_success: last_success(lines.iter()),
        splits: Vec::new(),
    })))
}

/// Fine-tunes the vision generalist of folder `init` on the training tasks `tasks` (its cluster's)
/// by PPO with the backbone frozen, into the stage folder.
pub(crate) fn specialist(
    env: &mut StageEnv,
    init: &Path,
    tasks: &[usize],
    par: Par,
) -> Result<Ran> {
    let cfg = stage_config(env);
    let spec = &cfg.gigsl.specialist;
    let (mut student, mut critic) = load_student(init, &cfg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut runner = EnvRunner::new(spec.ppo.num_envs, &env.cfg().env, env.shared.model.clone());
    env.progress.message(&format!(
        "PPO with the backbone frozen on {} tasks, {} iterations",
        tasks.len(),
        spec.iterations
    ));
    let lines = finetune_vision(
        &mut student,
        &mut critic,
        spec,
        &mut runner,
        &subset(&env.shared.train, tasks),
        &cfg.render,
        &mut rng,
        par,
        &mut env.progress,
    )?;
    write_student_files(&env.dir, &student, &critic, &lines, &cfg)?;
    Ok(Ran::Done(StageResult::Vision(VisionResult {
        step: VisionStep::Specialist,
        iterations: spec.iterations,
        env_steps: lines
            .last()
            .and_then(|l| l["env_steps"].as_u64())
            .unwrap_or(0),
        last_success: last_success(lines.iter()),
        splits: Vec::new(),
    })))
}

/// Evaluates the vision generalist of folder `student` on the three splits, on the episodes of the
/// state generalists' evaluations (`eval.json`, `eval.md`).
pub(crate) fn evaluate(env: &mut StageEnv, student: &Path, par: Par) -> Result<Ran> {
    let cfg = stage_config(env);
    let (mut s, _) = load_student(student, &cfg)?;
    let tcfg = env.cfg();
    let shared = env.shared;
    env.progress.message(&format!(
        "evaluating the vision student {} on the three splits",
        student.display()
    ));
    let mut splits = Vec::new();
    for split in EVAL_SPLITS {
        let set = tcfg.tasks.eval_set(split, &shared.train, &shared.source)?;
        let n = tcfg.eval_envs().min(set.tasks.len());
        let mut r = EnvRunner::new(n, &tcfg.env, shared.model.clone());
        let st = r.evaluate_with(&set, &mut |envs, obs, _, actions| {
            student_actions(&mut s, &cfg.render, envs, obs, actions, par);
            Ok(())
        })?;
        splits.push(SplitResult::of(split, &st));
    }
    write_atomic(&env.dir.join("eval.md"), eval_markdown(&splits).as_bytes())?;
    let json = serde_json::to_vec_pretty(&splits).expect("eval serialises");
    write_atomic(&env.dir.join("eval.json"), &json)?;
    Ok(Ran::Done(StageResult::Vision(VisionResult {
        step: VisionStep::Eval,
        iterations: 0,
        env_steps: 0,
        last_success: None,
        splits,
    })))
}
