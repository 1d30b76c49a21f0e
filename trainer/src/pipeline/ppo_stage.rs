//! A learner stage: one curriculum level or one specialist. Its folder is a run folder of its own
//! (`config.toml`, `metrics.jsonl`, `checkpoints/`, `learning_curve.png`), trained by the PPO loop of
//! `unidex train` — or, with `pipeline.learner = "dagger"`, by its warm-start DAgger rounds from the
//! scripted grasp, one whole episode of every env per round, with the aggregated dataset in every
//! checkpoint — with its checkpoints between episodes, so a killed stage resumes bit-exactly, plus
//! `tasks.json` (the training-task indices it trains on). With snapshot selection
//! (`train.select_every`, PPO learner) it validates its mean-action policy on jittered starts of its
//! own tasks, keeps the best snapshot in `best/` (with Adam, which the next level may continue),
//! hands that on instead of its last checkpoint, and ends at the first validation that reaches
//! `pipeline.level_validation_target`.

use std::path::Path;

use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};

use super::geometry_stage::encoder_path;
use super::level_rule::{window_success, LevelRule};
use super::stage_env::{subset, Ran, StageEnv};
use super::{Learner, PpoResult, SelectedSnapshot, StageResult};
use crate::geometry::PointCloudAe;
use crate::nn::load_checkpoint;
use crate::ppo::RolloutBuffer;
use crate::runner::EnvRunner;
use crate::train::run_dir::write_atomic;
use crate::train::selection::{self, Selection, Validation};
use crate::train::{
    fresh_model, log_iteration, ppo_iteration, runner_file::restore_runner_from,
    save_ppo_checkpoint, save_warm_checkpoint, train_state, warm_start_step, PpoClock, Progress,
    RunDir, WarmStart,
};
use crate::{Result, TrainError};

/// What a PPO stage trains.
pub(crate) struct PpoStage<'a> {
    /// Its training tasks (indices into the run's training tasks).
    pub tasks: &'a [usize],
    /// The checkpoint folder of the policy it starts from (actor, critic, `log σ`, normaliser; Adam
    /// starts afresh unless `carry_optimizer`); `None`: a fresh network from the stage's seed.
    pub init: Option<&'a Path>,
    /// Also continue `init`'s Adam (moments, step, learning rate): a curriculum level after the
    /// first with `pipeline.level_carry_optimizer`.
    pub carry_optimizer: bool,
    /// Most PPO iterations.
    pub iterations: usize,
    /// Ends the stage when its success saturates (curriculum levels); `None`: runs `iterations`.
    pub rule: Option<LevelRule>,
}

/// Trains the stage to its end (or to the stop signal), continuing from its newest checkpoint.
pub(crate) fn run(env: &mut StageEnv, spec: &PpoStage, par: Par) -> Result<Ran> {
    let dagger = env.pipeline().learner == Learner::Dagger;
    let mut cfg = env.stage_config(spec.iterations);
    let per_episode = cfg.iterations_per_episode();
    if dagger {
        cfg.warm_start.rounds = spec.iterations / per_episode;
    }
    let run = RunDir::new(&env.dir);
    run.init(&cfg)?;
    let set = subset(&env.shared.train, spec.tasks);
    let tasks = serde_json::to_vec(&serde_json::json!({ "tasks": spec.tasks })).expect("JSON");
    write_atomic(&env.dir.join("tasks.json"), &tasks)?;
    let (mut ac, mut adam) = fresh_model(&cfg);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(2);
    let mut clock = PpoClock::default();
    let resumed = run.restore_latest(&mut ac, &mut adam)?;
    let is_resumed = resumed.is_some();
    match resumed {
        Some((st, dir)) => {
            rng = st.rng.restore(&dir)?;
            clock = PpoClock::of(&st);
            env.progress
                .message(&format!("resumed at iteration {}", clock.iteration));
        }
        None => {
            if let Some(init) = spec.init {
                let carried = (spec.carry_optimizer && !dagger).then_some(&mut adam);
                RunDir::load_from(init, &mut ac, carried)?;
            }
            if dagger {
                // DAgger trains the mean and the critic only; σ is set to the warm start's
                // `ppo_std`, the noise of this policy's rollouts when it is distilled (eq. 1).
                adam.lr = cfg.warm_start.learning_rate;
                ac.set_std(cfg.warm_start.ppo_std);
            }
            env.progress.message(&format!(
                "{} on {} tasks, at most {} iterations, from {}",
                if dagger { "DAgger" } else { "PPO" },
                set.tasks.len(),
                spec.iterations,
                spec.init
                    .map_or("a fresh network".into(), |p| p.display().to_string())
            ));
        }
    }
    run.truncate_metrics(clock.iteration)?;
    let mut success = per_iteration_success(&run.read_metrics()?);
    if success.len() != clock.iteration {
        return Err(TrainError::RunDir {
            path: run.metrics_path(),
            message: format!(
                "{} lines for the {} iterations of the newest checkpoint",
                success.len(),
                clock.iteration
            ),
        });
    }
    let saturated = |s: &[Option<f64>]| spec.rule.is_some_and(|r| r.saturated(s));
    let mut done = saturated(&success);
    // Snapshot selection: validation of the mean action, the stage hands on its best snapshot.
    let mut selection = if dagger {
        None
    } else {
        Selection::open(&run, &cfg, &set, is_resumed)?
    };
    let target = env.pipeline().level_validation_target;
    let reached = |v: &Validation| reaches(v, target);
    done |= ended_by_target(
        selection.as_ref().and_then(Selection::best),
        clock.iteration,
        target,
    );
    let mut encoder = match (&selection, &env.shared.train.features) {
        (Some(_), Some(_)) => {
            let mut ae = PointCloudAe::new(&cfg.geometry.ae);
            load_checkpoint(&encoder_path(&env.shared.root), &mut ae, None)?;
            Some(ae)
        }
        _ => None,
    };
    let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, env.shared.model.clone());
    if let Some(dir) = run.latest()? {
        restore_runner_from(&dir, &mut runner, &set)?;
    }
    let mut buf = RolloutBuffer::new(cfg.ppo.rollout_steps, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
    let mut warm = if dagger {
        WarmStart::open(&cfg, run.latest()?.as_deref(), clock.iteration)?
    } else {
        None
    };
    env.progress.start(clock.iteration, spec.iterations);
    while clock.iteration < spec.iterations && !done {
        if let Some(state) = warm.as_mut() {
            let line = warm_start_step(
                &run,
                &mut runner,
                &mut ac,
                &mut adam,
                &set,
                state,
                &cfg,
                &mut clock,
                &mut rng,
                &mut env.progress,
                par,
            )?;
            success.extend(std::iter::repeat_n(None, per_episode - 1));
            success.push(line["success_rate"].as_f64());
            done = saturated(&success);
            let i = clock.iteration;
            let end = done || i == spec.iterations;
            if end || i.is_multiple_of(cfg.train.checkpoint_every) {
                save_warm_checkpoint(&run, &ac, &adam, &rng, clock, &cfg, state)?;
            }
            if env.should_stop(i) && !end {
                return Ok(Ran::Stopped);
            }
            continue;
        }
        let mut m = ppo_iteration(
            &mut runner,
            &mut ac,
            &mut adam,
            &mut buf,
            &set,
            &mut rng,
            &cfg.ppo,
            &mut clock,
            par,
        )?;
        success.push(m.success_rate);
        done = saturated(&success);
        let i = clock.iteration;
        if let Some(sel) = selection
            .as_mut()
            .filter(|_| done || selection::due(&cfg, i))
        {
            // Before the checkpoint: a kill in between re-validates this snapshot on resume.
            let state = train_state(&ac, &rng, clock);
            let v = sel.validate(
                &run,
                &cfg,
                &mut ac,
                Some(&adam),
                encoder.as_mut(),
                env.shared.model.clone(),
                &state,
                par,
            )?;
            m.validation_success = Some(v.success_rate());
            done |= reached(&v);
            env.progress.message(&format!(
                "validation at iteration {i}: {}/{}{}",
                v.successes,
                v.episodes,
                if reached(&v) {
                    ", the target: the stage ends"
                } else {
                    ""
                }
            ));
        }
        log_iteration(&run, &m, clock.wall_s)?;
        env.progress.iteration(&m);
        let end = done || i == spec.iterations;
        if end || i.is_multiple_of(cfg.train.checkpoint_every) {
            save_ppo_checkpoint(&run, &ac, &adam, &rng, clock, &cfg, &runner)?;
        }
        if env.should_stop(i) && !end {
            return Ok(Ran::Stopped);
        }
    }
    let curve = env.dir.join("learning_curve.png");
    crate::plot::learning_curve(&curve, &env.name, &run.read_metrics()?, 4)?;
    let window = env.pipeline().level_window.min(success.len());
    Ok(Ran::Done(StageResult::Ppo(PpoResult {
        tasks: spec.tasks.len(),
        iterations: clock.iteration,
        env_steps: clock.env_steps,
        saturated: done && clock.iteration < spec.iterations,
        last_success: window_success(&success[success.len() - window..]),
        selected: selection
            .as_ref()
            .and_then(Selection::best)
            .map(|b| SelectedSnapshot {
                iteration: b.iteration,
                validation_success: b.success_rate(),
            }),
    })))
}

/// True when validation `v` ends its stage: a target is set (> 0) and its success reaches it.
fn reaches(v: &Validation, target: f64) -> bool {
    target > 0.0 && v.success_rate() >= target
}

/// True when a stage resumed after `iteration` iterations, whose best validated snapshot is
/// `best`, had ended by the validation target. A stage ends at the first validation that reaches
/// the target, so no earlier one did and the best snapshot is that one; when it was taken after
/// the newest checkpoint (a kill in between), the resumed stage re-validates it on the way there.
fn ended_by_target(best: Option<Validation>, iteration: usize, target: f64) -> bool {
    best.is_some_and(|b| b.iteration <= iteration && reaches(&b, target))
}

/// One entry per iteration from a stage's metrics lines: a PPO line per iteration, a DAgger line
/// per round at the round's last iteration (`None` where no line, or no episode, ended).
fn per_iteration_success(lines: &[serde_json::Value]) -> Vec<Option<f64>> {
    let mut s = Vec::new();
    for v in lines {
        let Some(i) = v["iteration"].as_u64() else {
            continue;
        };
        s.resize((i as usize).saturating_sub(1).max(s.len()), None);
        s.push(v["success_rate"].as_f64());
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(iteration: usize, successes: usize) -> Validation {
        Validation {
            iteration,
            env_steps: 1024 * iteration as u64,
            episodes: 32,
            successes,
            sticky_successes: successes,
        }
    }

    #[test]
    fn a_stage_ends_at_a_validation_that_reaches_the_target_and_a_resumed_one_knows_it() {
        // 26 of 32 = 81%: reaches 0.8, not 0.85; a target of 0 never ends a stage.
        assert!(reaches(&v(100, 26), 0.8) && !reaches(&v(100, 26), 0.85));
        assert!(!reaches(&v(100, 32), 0.0));
        // Resumed at the iteration of a best snapshot at the target: ended there.
        assert!(ended_by_target(Some(v(300, 26)), 300, 0.8));
        // The snapshot was taken after the newest checkpoint (killed in between): not yet, the
        // stage re-validates it on the way.
        assert!(!ended_by_target(Some(v(300, 26)), 250, 0.8));
        // Below the target, or no validation yet: goes on.
        assert!(!ended_by_target(Some(v(300, 25)), 300, 0.8));
        assert!(!ended_by_target(None, 300, 0.8));
    }
}
