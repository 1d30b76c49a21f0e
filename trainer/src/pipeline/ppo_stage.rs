//! A learner stage: one curriculum level or one specialist. Its folder is a run folder of its own
//! (`config.toml`, `metrics.jsonl`, `checkpoints/`, `learning_curve.png`), trained by the PPO loop of
//! `unidex train` — or, with `pipeline.learner = "dagger"`, by its warm-start DAgger rounds from the
//! scripted grasp, one whole episode of every env per round, with the aggregated dataset in every
//! checkpoint — with its checkpoints between episodes, so a killed stage resumes bit-exactly, plus
//! `tasks.json` (the training-task indices it trains on).

use std::path::Path;

use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};

use super::level_rule::{window_success, LevelRule};
use super::stage_env::{subset, Ran, StageEnv};
use super::{Learner, PpoResult, StageResult};
use crate::ppo::RolloutBuffer;
use crate::runner::EnvRunner;
use crate::train::run_dir::write_atomic;
use crate::train::{
    fresh_model, log_iteration, ppo_iteration, runner_file::restore_runner_from,
    save_ppo_checkpoint, save_warm_checkpoint, warm_start_step, PpoClock, Progress, RunDir,
    WarmStart,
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
    match run.restore_latest(&mut ac, &mut adam)? {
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
        let m = ppo_iteration(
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
        log_iteration(&run, &m, clock.wall_s)?;
        env.progress.iteration(&m);
        success.push(m.success_rate);
        done = saturated(&success);
        let i = clock.iteration;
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
        saturated: done,
        last_success: window_success(&success[success.len() - window..]),
    })))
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
