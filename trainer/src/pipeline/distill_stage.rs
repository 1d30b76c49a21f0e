//! A distillation stage (sec. 4.2, eq. 1): the generalist `SG_i` is the student; it rolls out on
//! every training task, each visited state is labelled by the specialist of its task's cluster,
//! and the student learns the labels and a critic (DAgger + value), giving `SG_{i+1}`.
//!
//! Its folder is a run folder: `config.toml` (the run's config with `ppo.rollout_steps` = the DAgger
//! rollout steps, `ppo.epochs` = the distillation epochs), `metrics.jsonl` (success of the student's
//! rollouts, both loss terms), and `checkpoints/iter-N/` holding the student, Adam, the RNG and the
//! DAgger buffer (`dagger.safetensors`), taken between episodes, so a resumed distillation continues
//! bit-exactly.

use std::path::{Path, PathBuf};
use std::time::Instant;

use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};

use super::stage_env::{Ran, StageEnv};
use super::{DistillResult, StageResult};
use crate::distill::{dagger_iteration, DaggerBuffer};
use crate::ppo::{ActorCritic, RolloutBuffer, UpdateStats};
use crate::runner::EnvRunner;
use crate::train::run_dir::{RngState, TrainState, STATE_FORMAT, STATE_VERSION};
use crate::train::runner_file::{restore_runner_from, save_runner_into};
use crate::train::{fresh_model, IterationMetrics, PpoClock, Progress, RunDir};
use crate::{Result, TrainError};

/// The DAgger buffer's file in a distillation checkpoint.
const BUFFER_FILE: &str = "dagger.safetensors";

/// What a distillation stage distils.
pub(crate) struct DistillStage<'a> {
    /// The checkpoint folder of `SG_i`, the student's starting point (Adam starts afresh).
    pub init: &'a Path,
    /// `(cluster, final checkpoint folder)` of every specialist.
    pub teachers: &'a [(usize, PathBuf)],
    /// The cluster of every training task.
    pub assignment: &'a [usize],
}

/// Runs the DAgger iterations to the end (or to the stop signal), continuing from the newest
/// checkpoint.
pub(crate) fn run(env: &mut StageEnv, spec: &DistillStage, par: Par) -> Result<Ran> {
    let p = env.pipeline().clone();
    let mut cfg = env.stage_config(p.distill_iterations);
    cfg.ppo.rollout_steps = p.dagger_rollout_steps;
    cfg.ppo.epochs = p.distill_epochs;
    if p.distill_minibatches > 0 {
        cfg.ppo.minibatches = p.distill_minibatches;
    }
    cfg.train.checkpoint_every = p.distill_checkpoint_every;
    let run = RunDir::new(&env.dir);
    run.init(&cfg)?;
    let train = &env.shared.train;
    let (mut student, mut adam) = fresh_model(&cfg);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(2);
    let mut clock = PpoClock::default();
    let mut data = DaggerBuffer::new(p.dagger_buffer, OBS_DIM, ACTION_DIM);
    match run.restore_latest(&mut student, &mut adam)? {
        Some((st, dir)) => {
            rng = st.rng.restore(&dir)?;
            clock = PpoClock::of(&st);
            data = DaggerBuffer::load(&dir.join(BUFFER_FILE))?;
            if data.capacity != p.dagger_buffer {
                return Err(TrainError::RunDir {
                    path: dir.join(BUFFER_FILE),
                    message: format!(
                        "holds {} samples, pipeline.dagger_buffer is {}",
                        data.capacity, p.dagger_buffer
                    ),
                });
            }
            env.progress
                .message(&format!("resumed at iteration {}", clock.iteration));
        }
        None => {
            RunDir::load_from(spec.init, &mut student, None)?;
            env.progress.message(&format!(
                "DAgger from {} specialists into the student {}, {} iterations",
                spec.teachers.len(),
                spec.init.display(),
                p.distill_iterations
            ));
        }
    }
    run.truncate_metrics(clock.iteration)?;
    let mut teachers: Vec<ActorCritic> = Vec::with_capacity(spec.teachers.len());
    let mut index = vec![usize::MAX; p.n_clusters];
    for (k, (cluster, dir)) in spec.teachers.iter().enumerate() {
        let (mut t, _) = fresh_model(&cfg);
        RunDir::load_from(dir, &mut t, None)?;
        teachers.push(t);
        index[*cluster] = k;
    }
    let teacher_of = |task: usize| index[spec.assignment[task]];
    let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, env.shared.model.clone());
    if let Some(dir) = run.latest()? {
        restore_runner_from(&dir, &mut runner, train)?;
    }
    let mut buf = RolloutBuffer::new(
        p.dagger_rollout_steps,
        cfg.ppo.num_envs,
        OBS_DIM,
        ACTION_DIM,
    );
    let total = p.distill_iterations;
    env.progress.start(clock.iteration, total);
    while clock.iteration < total {
        let t0 = Instant::now();
        let (st, loss) = dagger_iteration(
            &mut runner,
            &mut student,
            &mut teachers,
            &teacher_of,
            train,
            &mut buf,
            &mut data,
            &mut adam,
            &cfg.ppo,
            p.distill_epochs,
            p.distill_labels,
            &mut rng,
            par,
        )?;
        clock.iteration += 1;
        clock.env_steps += st.env_steps as u64;
        let dt = t0.elapsed().as_secs_f64();
        clock.wall_s += dt;
        let std = student.std();
        let m = IterationMetrics {
            iteration: clock.iteration,
            env_steps: clock.env_steps,
            success_rate: (st.episodes > 0).then(|| st.success_rate()),
            sticky_success_rate: (st.episodes > 0).then(|| st.sticky_success_rate()),
            episode_reward: (st.episodes > 0).then(|| st.mean_reward()),
            step_reward: buf.rewards.iter().map(|&r| r as f64).sum::<f64>() / buf.len() as f64,
            update: UpdateStats {
                policy_loss: loss.action as f32,
                value_loss: loss.value as f32,
                learning_rate: adam.lr,
                mean_std: std.iter().sum::<f32>() / std.len() as f32,
                ..Default::default()
            },
            steps_per_s: st.env_steps as f64 / dt.max(1e-9),
            sim_s: st.sim_s,
            policy_s: st.policy_s,
            update_s: (dt - st.sim_s - st.policy_s).max(0.0),
            lift_height: None,
            lr_floor: None,
            kl_target: None,
            gamma: None,
            validation_success: None,
        };
        let mut line = serde_json::to_value(&m).expect("metrics serialise");
        line["action_loss"] = serde_json::json!(loss.action);
        line["value_loss"] = serde_json::json!(loss.value);
        line["buffer"] = serde_json::json!(data.len());
        line["wall_s"] = serde_json::json!(clock.wall_s);
        run.append_metrics(&line)?;
        env.progress.iteration(&m);
        let i = clock.iteration;
        if i == total || i.is_multiple_of(cfg.train.checkpoint_every) {
            let state = TrainState {
                format: STATE_FORMAT.into(),
                version: STATE_VERSION,
                iteration: i,
                env_steps: clock.env_steps,
                wall_s: clock.wall_s,
                norm: student.norm.clone(),
                value_norm: student.value_norm.clone(),
                rng: RngState::of(&rng),
                lr_floor: Default::default(),
            };
            run.save_with(
                &student,
                &adam,
                &state,
                &cfg,
                cfg.train.keep_checkpoints,
                &|tmp| {
                    data.save(&tmp.join(BUFFER_FILE))?;
                    save_runner_into(tmp, &runner, cfg.ppo.desync_episodes)
                },
            )?;
        }
        if env.should_stop(i) && i < total {
            return Ok(Ran::Stopped);
        }
    }
    // The losses of the last iteration, from the metrics (a stage resumed at its end reports the
    // same numbers as one that ran straight through).
    let last = run.read_metrics()?.pop().unwrap_or_default();
    let metric = |k: &str| {
        last[k].as_f64().ok_or_else(|| TrainError::RunDir {
            path: run.metrics_path(),
            message: format!("the last line has no {k}"),
        })
    };
    Ok(Ran::Done(StageResult::Distill(DistillResult {
        teachers: spec.teachers.len(),
        iterations: clock.iteration,
        env_steps: clock.env_steps,
        action_loss: metric("action_loss")?,
        value_loss: metric("value_loss")?,
    })))
}
