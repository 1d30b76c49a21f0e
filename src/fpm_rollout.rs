//! `unidex rollout --policy RUN` where RUN is a finished `unidex fpm` expert run: the expert's mean
//! action on the run's goals (episode k: goal k mod goals, placement seed `seed + k`), each episode
//! optionally recorded to MCAP with the goal grasp drawn in Foxglove (`/scene`, `goal/object` and
//! `goal/hand/BODY`) and replayable by `unidex replay`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use unidex_sim::arm::ArmModel;
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::record::{fpm_header_for, EpisodeRecorder};
use unidex_sim::tasks::fpm::{FpmEnv, FPM_ACTION_DIM};
use unidex_trainer::fpm::{load_tasks, FpmConfig, FpmExpert};

/// Whether `policy` names a run folder of `unidex fpm` (its `config.toml` is an expert config).
pub fn is_fpm_run(policy: &str) -> bool {
    std::fs::read_to_string(Path::new(policy).join("config.toml"))
        .is_ok_and(|t| FpmConfig::from_toml_str(&t, "config.toml").is_ok())
}

/// Plays `episodes` mean-action episodes of the expert in `run`, recording episode k to
/// `record`'s k-th file when given.
pub fn fpm_rollout(run: &Path, episodes: usize, seed: u64, record: Option<PathBuf>) -> Result<()> {
    let mut expert = FpmExpert::load(run)?;
    let source = run.join("config.toml").display().to_string();
    let tasks = load_tasks(&expert.cfg, &source)?;
    let env_cfg = expert.cfg.eval_env();
    let read = |p: &Path| -> Result<(String, PathBuf)> {
        let path = asset_path(p);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading URDF {}", path.display()))?;
        Ok((text, path))
    };
    let (hand_text, hand_path) = read(&env_cfg.hand_urdf)?;
    let (arm_text, arm_path) = read(&env_cfg.arm_urdf)?;
    let hand = std::sync::Arc::new(HandModel::from_urdf_str(&hand_text, &hand_path)?);
    let arm = std::sync::Arc::new(ArmModel::from_urdf_str(&arm_text, &arm_path)?);
    let mut env = FpmEnv::new(env_cfg, hand, arm)?;
    let policy = format!("fpm expert {}", run.display());
    let mut ok = 0;
    for k in 0..episodes {
        let task = &tasks[k % tasks.len()];
        let s = seed + k as u64;
        let mut obs = env.reset(&task.object, task.goal, s);
        let path = record.as_ref().map(|r| crate::episode_path(r, k, episodes));
        let mut rec = match &path {
            Some(p) => {
                let header =
                    fpm_header_for(&env, s, &task.object, [&hand_text, &arm_text], &policy);
                let mut r = EpisodeRecorder::create(p, &header, &env)?;
                r.record_initial_observation(&env, &obs)?;
                Some(r)
            }
            None => None,
        };
        let mut reward = 0.0f64;
        let (success, errors) = loop {
            let a = expert
                .ac
                .mean(&expert.ac.normalized(&obs), unidex_trainer::nn::Par::Seq);
            let action: Vec<f32> = a.as_slice()[..FPM_ACTION_DIM].to_vec();
            let (step, next) = env.step(&action)?;
            obs = next;
            if let Some(r) = rec.as_mut() {
                r.record_fpm_step(&env, &action, &step, &obs)?;
            }
            reward += f64::from(step.reward.total);
            if step.done {
                let e = step.reward.errors;
                break (step.success, [e.position, e.rotation, e.joints]);
            }
        };
        if let Some(r) = rec {
            r.finish()?;
        }
        ok += usize::from(success);
        println!(
            "episode {k}: {:<32} success={success} reward={reward:.2} steps={} errors {:.3} m {:.2} rad {:.2} rad{}",
            task.name,
            env.steps(),
            errors[0],
            errors[1],
            errors[2],
            path.map(|p| format!(" -> {}", p.display()))
                .unwrap_or_default()
        );
    }
    println!("success {ok}/{episodes}");
    Ok(())
}
