//! `unidex fpm`: train one FPM expert on a set of synthesised goals and evaluate its mean action.
//!
//! ```text
//! R/config.toml      the config as run
//! R/metrics.jsonl    one line per PPO iteration (FpmIteration)
//! R/eval.json        mean-action success over `eval_episodes` placements of every goal
//! R/learning_curve.png
//! ```

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::arm::ArmModel;
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::{default_cache_dir, LibraryConfig, ObjectLibrary, Split};
use unidex_sim::tasks::fpm::{FpmEnv, FpmEnvConfig, Goal, FPM_ACTION_DIM, FPM_OBS_DIM};
use unidex_sim::TaskObject;

use super::expert::{fpm_iteration, metrics_path, FpmRunner, FpmTask};
use crate::nn::Adam;
use crate::ppo::{ActorCritic, PpoConfig, RolloutBuffer};
use crate::train::with_threads;
use crate::{Result, TrainError};

/// The config of one expert run (TOML).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FpmConfig {
    /// Seed of the network, the goal draws and the placements. Default 1.
    #[serde(default = "one")]
    pub seed: u64,
    /// Worker threads (0: one per core). Default 2.
    #[serde(default = "two")]
    pub threads: usize,
    /// `goals.json` written by `unidex goals` (relative to the working directory).
    pub goals: PathBuf,
    /// Objects whose training-split goals are used (instance names); empty: every object's.
    #[serde(default)]
    pub objects: Vec<String>,
    /// At most this many goals, the first of the file after the filter (0: all).
    #[serde(default)]
    pub max_goals: usize,
    /// Seed of the object library the goals were made on (`unidex goals`' `library_seed`).
    #[serde(default)]
    pub library_seed: u64,
    /// Instances per category of that library. Default 140.
    #[serde(default = "instances")]
    pub instances_per_category: usize,
    /// PPO iterations.
    pub iterations: usize,
    /// Mean-action episodes per goal in the final evaluation. Default 10.
    #[serde(default = "ten")]
    pub eval_episodes: usize,
    /// The environment (and its reward: `[env.reward] kind = "mutual" | "sum"`).
    #[serde(default)]
    pub env: FpmEnvConfig,
    /// PPO.
    #[serde(default)]
    pub ppo: PpoConfig,
}

fn one() -> u64 {
    1
}
fn two() -> usize {
    2
}
fn ten() -> usize {
    10
}
fn instances() -> usize {
    LibraryConfig::default().instances_per_category
}

fn bad(source: &str, field: &str, message: String) -> TrainError {
    TrainError::Config {
        source_name: source.into(),
        field: field.into(),
        message,
    }
}

impl FpmConfig {
    /// Parses and checks a config; errors name the file and the field.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let cfg: FpmConfig =
            toml::from_str(text).map_err(|e| bad(source, "(toml)", e.to_string()))?;
        if cfg.iterations == 0 {
            return Err(bad(source, "iterations", "expected at least 1".into()));
        }
        cfg.ppo.validate(source)?;
        cfg.env.validate()?;
        Ok(cfg)
    }
}

/// The training tasks of `cfg`: its goals with their objects built from the library.
pub fn load_tasks(cfg: &FpmConfig, source: &str) -> Result<Vec<FpmTask>> {
    let text = std::fs::read_to_string(&cfg.goals).map_err(|e| TrainError::Io {
        path: cfg.goals.clone(),
        source: e,
    })?;
    let goals: Vec<Goal> = serde_json::from_str(&text).map_err(|e| TrainError::RunDir {
        path: cfg.goals.clone(),
        message: format!("not a goals.json of `unidex goals`: {e}"),
    })?;
    let mut goals: Vec<Goal> = goals
        .into_iter()
        .filter(|g| g.split == Split::Train)
        .filter(|g| cfg.objects.is_empty() || cfg.objects.contains(&g.object))
        .collect();
    if cfg.max_goals > 0 {
        goals.truncate(cfg.max_goals);
    }
    if goals.is_empty() {
        return Err(bad(
            source,
            "objects",
            format!(
                "{}: no training goals of these objects",
                cfg.goals.display()
            ),
        ));
    }
    let lib = ObjectLibrary::generate(&LibraryConfig {
        seed: cfg.library_seed,
        instances_per_category: cfg.instances_per_category,
        ..Default::default()
    })
    .map_err(unidex_sim::SimError::from)?;
    let cache = default_cache_dir();
    let mut objects: BTreeMap<String, Arc<TaskObject>> = BTreeMap::new();
    let mut tasks = Vec::with_capacity(goals.len());
    for g in goals {
        if !objects.contains_key(&g.object) {
            let spec = lib
                .specs
                .iter()
                .find(|s| s.name == g.object)
                .ok_or_else(|| {
                    bad(
                        source,
                        "library_seed",
                        format!("object `{}` of the goals is not in this library", g.object),
                    )
                })?;
            objects.insert(
                g.object.clone(),
                Arc::new(TaskObject::from_spec(spec, Some(&cache))?),
            );
        }
        tasks.push(FpmTask {
            object: objects[&g.object].clone(),
            goal: g.grasp,
        });
    }
    Ok(tasks)
}

fn io(path: &Path, e: std::io::Error) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

/// Trains and evaluates one expert into `out`; prints progress every `report_every` iterations.
pub fn run_fpm(cfg: &FpmConfig, source: &str, out: &Path, report_every: usize) -> Result<()> {
    let tasks = load_tasks(cfg, source)?;
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let text = toml::to_string(cfg).map_err(|e| bad(source, "(toml)", e.to_string()))?;
    std::fs::write(out.join("config.toml"), text).map_err(|e| io(out, e))?;
    let hand_path = asset_path(&cfg.env.hand_urdf);
    let hand = Arc::new(HandModel::from_urdf_file(&hand_path)?);
    let arm = Arc::new(ArmModel::from_urdf_file(&asset_path(&cfg.env.arm_urdf))?);
    let envs = (0..cfg.ppo.num_envs)
        .map(|_| FpmEnv::new(cfg.env.clone(), hand.clone(), arm.clone()))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let mut runner = FpmRunner::new(envs, cfg.seed);
    let mut init = ChaCha8Rng::seed_from_u64(cfg.seed);
    init.set_stream(1);
    let mut ac = ActorCritic::new(FPM_OBS_DIM, FPM_ACTION_DIM, &cfg.ppo, &mut init);
    let mut adam = Adam::new(cfg.ppo.learning_rate);
    adam.max_grad_norm = Some(cfg.ppo.max_grad_norm);
    let mut buf = RolloutBuffer::new(
        cfg.ppo.rollout_steps,
        cfg.ppo.num_envs,
        FPM_OBS_DIM,
        FPM_ACTION_DIM,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(2);
    let metrics = metrics_path(out);
    let mut file = std::fs::File::create(&metrics).map_err(|e| io(&metrics, e))?;
    let t0 = Instant::now();
    println!(
        "FPM expert: {} goals on {} envs, {} iterations ({} env steps)",
        tasks.len(),
        cfg.ppo.num_envs,
        cfg.iterations,
        cfg.iterations * cfg.ppo.num_envs * cfg.ppo.rollout_steps
    );
    let (ok, n, factor) = with_threads(cfg.threads, |par| -> Result<(usize, usize, f64)> {
        let mut env_steps = 0u64;
        let mut lines: Vec<serde_json::Value> = Vec::new();
        for it in 1..=cfg.iterations {
            let m = fpm_iteration(
                &mut runner,
                &mut ac,
                &mut adam,
                &mut buf,
                &tasks,
                &mut rng,
                &cfg.ppo,
                it,
                &mut env_steps,
                par,
            )?;
            let line =
                serde_json::to_value(&m).map_err(|e| bad(source, "(metrics)", e.to_string()))?;
            writeln!(file, "{line}").map_err(|e| io(&metrics, e))?;
            lines.push(line);
            if it % report_every.max(1) == 0 || it == cfg.iterations {
                let recent: Vec<&serde_json::Value> =
                    lines.iter().rev().take(report_every.max(1)).collect();
                let (eps, succ) = recent.iter().fold((0.0, 0.0), |(e, s), l| {
                    let k = l["episodes"].as_f64().unwrap_or(0.0);
                    (e + k, s + k * l["success_rate"].as_f64().unwrap_or(0.0))
                });
                println!(
                    "it {it:>5}  steps {:>9}  episodes {:>4}  success {:>5.1}%  step reward {:.3}  min factor {:.3}  lr {:.1e}  {:.0} s",
                    env_steps,
                    eps,
                    if eps > 0.0 { 100.0 * succ / eps } else { 0.0 },
                    m.step_reward,
                    m.step_min_factor,
                    m.update.learning_rate,
                    t0.elapsed().as_secs_f64()
                );
            }
        }
        let _ =
            crate::plot::learning_curve(&out.join("learning_curve.png"), "FPM expert", &lines, 10);
        runner.evaluate(&mut ac, &tasks, cfg.eval_episodes, 1_000_000, par)
    })??;
    let eval = serde_json::json!({
        "goals": tasks.len(),
        "episodes": n,
        "successes": ok,
        "success_rate": ok as f64 / n.max(1) as f64,
        "mean_last_min_factor": factor,
        "env_steps": cfg.iterations * cfg.ppo.num_envs * cfg.ppo.rollout_steps,
        "wall_s": t0.elapsed().as_secs_f64(),
    });
    let path = out.join("eval.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&eval).unwrap_or_default(),
    )
    .map_err(|e| io(&path, e))?;
    println!(
        "eval (mean action): {ok}/{n} = {:.1}% success, mean last-step min factor {factor:.3}",
        100.0 * ok as f64 / n.max(1) as f64
    );
    Ok(())
}
