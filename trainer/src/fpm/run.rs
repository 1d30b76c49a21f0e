//! `unidex fpm`: train one FPM expert on a set of synthesised goals and evaluate its mean action.
//!
//! ```text
//! R/config.toml      the config as run
//! R/metrics.jsonl    one line per PPO iteration (FpmIteration)
//! R/checkpoints/iter-NNNNNN/   model.safetensors (actor-critic and Adam), state.json (counters,
//!                    normaliser, RNG, and the runner's envs: task, seed, actions since reset);
//!                    the newest `keep_checkpoints`, each complete or absent
//!                    (`unidex fpm --resume` continues from the newest, bit-identically)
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
use unidex_sim::tasks::fpm::{
    goal_clearance_at_rest, FpmEnvConfig, Goal, FPM_ACTION_DIM, FPM_OBS_DIM,
};
use unidex_sim::TaskObject;

use super::curriculum::{CurriculumState, CurriculumStep, GoalCurriculum, ToleranceCurriculum};
use super::expert::{fpm_iteration, metrics_path, FpmEval, FpmRunner, FpmRunnerState, FpmTask};
use crate::nn::{load_checkpoint, save_checkpoint, Adam};
use crate::ppo::{ActorCritic, PpoConfig, RolloutBuffer, RunningNorm};
use crate::train::run_dir::{commit_folder, io, numbered_folders, write_atomic, RngState};
use crate::train::with_threads;
use crate::{Result, TrainError};

/// The first placement seed of the periodic validation (the final evaluation's start at 10^6).
const VALIDATION_SEED: u64 = 2_000_000;
/// The first placement seed of an expert's final evaluation (and of `unidex fpm-moe`'s).
pub const FINAL_EVAL_SEED: u64 = 1_000_000;

/// The clusters of an expert: one (`cluster = 3`, one expert of the mixture) or several
/// (`cluster = [2, 17]`, a single expert on their union).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ClusterSet {
    /// One cluster.
    One(usize),
    /// Several clusters.
    Many(Vec<usize>),
}

impl ClusterSet {
    /// The clusters, in the config's order.
    pub fn clusters(&self) -> Vec<usize> {
        match self {
            ClusterSet::One(k) => vec![*k],
            ClusterSet::Many(ks) => ks.clone(),
        }
    }
}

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
    /// `assignment.json` of `unidex goal-clusters` on these goals; with `cluster`, only that
    /// cluster's training goals are used: one expert of the mixture. Default unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clusters: Option<PathBuf>,
    /// The goal cluster this expert trains on, or a list of clusters (one expert on their union:
    /// the paper's SE on a subset); needs `clusters`. Default unset (every cluster).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster: Option<ClusterSet>,
    /// At most this many goals, the first of the file after the filter (0: all).
    #[serde(default)]
    pub max_goals: usize,
    /// Only these goals: indices into the goals left after the split, cluster, `objects` and
    /// `min_clearance` filters, in this order (before `max_goals`). Default empty: all of them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub goal_indices: Vec<usize>,
    /// Only the goals whose hand is at least this far (m) above the table top with the object at
    /// rest (`unidex_sim::tasks::fpm::goal_clearance_at_rest`; negative: into the table), e.g.
    /// −0.012 for the goals no more blocked than the one the one-goal expert learned: the goals
    /// reachable without moving the object first. Not in the paper. Default unset: every goal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_clearance: Option<f32>,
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
    /// Half extents (m) of the table region the validation and the final evaluation place the
    /// object in, instead of `[env] object_region`: e.g. ±1 cm around a one-goal task's fixed
    /// placement, so that its `eval_episodes` are different episodes (the grasp's jittered
    /// starts). Default unset (the training's region).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_object_region: Option<[f32; 2]>,
    /// Every this many iterations, the mean-action policy is validated on `eval_episodes`
    /// placements of every goal (seeds apart from the final evaluation's, envs of its own, so the
    /// training is bit-identical with or without it); logged as `validation_success` and
    /// `validation_min_factor` and drawn on the learning curve. Default 0 (none).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub validate_every: usize,
    /// A checkpoint every this many iterations (0: only the last); the last iteration always has
    /// one (the trained policy `unidex fpm-moe` loads). Default 50.
    #[serde(default = "fifty")]
    pub checkpoint_every: usize,
    /// Checkpoints kept. Default 2.
    #[serde(default = "two")]
    pub keep_checkpoints: usize,
    /// The environment (and its reward: `[env.reward] kind = "mutual" | "sum"`).
    #[serde(default)]
    pub env: FpmEnvConfig,
    /// PPO.
    #[serde(default)]
    pub ppo: PpoConfig,
    /// The tolerance curriculum (off by default).
    #[serde(default, skip_serializing_if = "ToleranceCurriculum::is_off")]
    pub tolerance: ToleranceCurriculum,
    /// The goal curriculum (off by default).
    #[serde(default, skip_serializing_if = "GoalCurriculum::is_off")]
    pub goal_curriculum: GoalCurriculum,
    /// A finished `unidex fpm` run whose final policy this expert starts from instead of a fresh
    /// initialisation: the actor, the critic and the observation (and value) normalisers, not the
    /// optimiser's moments, the iteration count or the curricula. UniDexFPM's **MoEF** (sec. V-B,
    /// Table II: the experts fine-tuned from the single expert, SE). Its `[ppo] hidden` must be
    /// this config's. Default unset (from scratch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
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
fn fifty() -> usize {
    50
}
fn is_zero(n: &usize) -> bool {
    *n == 0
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
    /// The env of the validation and the final evaluation: the training env with the placements
    /// of `eval_object_region` (else its own `object_region`).
    pub fn eval_env(&self) -> FpmEnvConfig {
        FpmEnvConfig {
            object_region: self.eval_object_region.unwrap_or(self.env.object_region),
            ..self.env.clone()
        }
    }

    /// Parses and checks a config; errors name the file and the field.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let cfg: FpmConfig =
            toml::from_str(text).map_err(|e| bad(source, "(toml)", e.to_string()))?;
        if cfg.iterations == 0 {
            return Err(bad(source, "iterations", "expected at least 1".into()));
        }
        if cfg.clusters.is_some() != cfg.cluster.is_some() {
            return Err(bad(
                source,
                "cluster",
                "expected both `clusters` (an assignment.json) and `cluster`, or neither".into(),
            ));
        }
        if cfg
            .cluster
            .as_ref()
            .is_some_and(|c| c.clusters().is_empty())
        {
            return Err(bad(
                source,
                "cluster",
                "expected at least one cluster".into(),
            ));
        }
        cfg.ppo.validate(source)?;
        if let Some((field, what)) = cfg.ppo.grasp_only_option() {
            return Err(bad(
                source,
                field,
                format!("{what} is a grasp-trainer option; not used by the FPM expert"),
            ));
        }
        cfg.env.validate()?;
        if let Some(region) = cfg.eval_object_region {
            FpmEnvConfig {
                object_region: region,
                ..cfg.env.clone()
            }
            .validate()
            .map_err(|e| bad(source, "eval_object_region", e.to_string()))?;
        }
        cfg.tolerance.validate(source)?;
        cfg.goal_curriculum.validate(source)?;
        if cfg.min_clearance.is_some_and(|c| !c.is_finite()) {
            return Err(bad(
                source,
                "min_clearance",
                "expected a finite distance in m".into(),
            ));
        }
        Ok(cfg)
    }
}

/// The object of every goal in `goals`, by instance name, built from the library of
/// `library_seed` and `instances_per_category` (geometry from the on-disk cache); an object the
/// library does not have is an error naming `source`'s `library_seed`.
pub fn goal_objects<'a>(
    goals: impl IntoIterator<Item = &'a Goal>,
    library_seed: u64,
    instances_per_category: usize,
    source: &str,
) -> Result<BTreeMap<String, Arc<TaskObject>>> {
    let lib = ObjectLibrary::generate(&LibraryConfig {
        seed: library_seed,
        instances_per_category,
        ..Default::default()
    })
    .map_err(unidex_sim::SimError::from)?;
    let cache = default_cache_dir();
    let mut objects = BTreeMap::new();
    for g in goals {
        if objects.contains_key(&g.object) {
            continue;
        }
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
    Ok(objects)
}

/// The training tasks of `cfg`: its goals with their objects built from the library.
pub fn load_tasks(cfg: &FpmConfig, source: &str) -> Result<Vec<FpmTask>> {
    let tasks = load_tasks_of_split(cfg, source, Split::Train)?;
    if tasks.is_empty() {
        let field = match cfg.min_clearance {
            Some(_) => "min_clearance",
            None => "objects",
        };
        return Err(bad(
            source,
            field,
            format!(
                "{}: no training goals of these objects and clusters{}",
                cfg.goals.display(),
                cfg.min_clearance.map_or(String::new(), |m| format!(
                    " clear the table by {m} m at rest"
                ))
            ),
        ));
    }
    Ok(tasks)
}

/// The goals of `split` that pass `cfg`'s cluster and object filters, with their objects (the
/// tasks of an evaluation on unseen objects or categories when `split` is a test split); possibly
/// none. `goal_indices` and `max_goals` pick among training goals, so they apply to `Train` only.
pub fn load_tasks_of_split(cfg: &FpmConfig, source: &str, split: Split) -> Result<Vec<FpmTask>> {
    let text = std::fs::read_to_string(&cfg.goals).map_err(|e| TrainError::Io {
        path: cfg.goals.clone(),
        source: e,
    })?;
    let goals: Vec<Goal> = serde_json::from_str(&text).map_err(|e| TrainError::RunDir {
        path: cfg.goals.clone(),
        message: format!("not a goals.json of `unidex goals`: {e}"),
    })?;
    let cluster_of: Vec<Option<usize>> = match (&cfg.clusters, &cfg.cluster) {
        (Some(path), Some(set)) => {
            let a = super::GoalAssignment::load(path, goals.len())?;
            let set = set.clusters();
            if let Some(k) = set.iter().find(|&&k| k >= a.n_clusters) {
                return Err(bad(
                    source,
                    "cluster",
                    format!("cluster {k} of the {} in {}", a.n_clusters, path.display()),
                ));
            }
            a.cluster
                .iter()
                .map(|&c| set.contains(&c).then_some(c))
                .collect()
        }
        _ => vec![None; goals.len()],
    };
    let all_clusters = cfg.cluster.is_none();
    let mut goals: Vec<(Goal, Option<usize>)> = goals
        .into_iter()
        .zip(cluster_of)
        .filter(|(_, c)| all_clusters || c.is_some())
        .filter(|(g, _)| g.split == split)
        .filter(|(g, _)| cfg.objects.is_empty() || cfg.objects.contains(&g.object))
        .collect();
    let objects_of = |goals: &[(Goal, Option<usize>)]| {
        goal_objects(
            goals.iter().map(|(g, _)| g),
            cfg.library_seed,
            cfg.instances_per_category,
            source,
        )
    };
    // The clearance filter needs the objects of every goal it looks at; they serve the tasks too.
    let mut objects = None;
    if let Some(min) = cfg.min_clearance {
        let hand = HandModel::from_urdf_file(&asset_path(&cfg.env.hand_urdf))?;
        let all = objects_of(&goals)?;
        goals.retain(|(g, _)| {
            goal_clearance_at_rest(&hand, &cfg.env, &all[&g.object], &g.grasp) >= min
        });
        objects = Some(all);
    }
    if split == Split::Train && !cfg.goal_indices.is_empty() {
        let n = goals.len();
        if let Some(&i) = cfg.goal_indices.iter().find(|&&i| i >= n) {
            return Err(bad(
                source,
                "goal_indices",
                format!("index {i}: only {n} goals are left after the filters"),
            ));
        }
        goals = cfg.goal_indices.iter().map(|&i| goals[i].clone()).collect();
    }
    if split == Split::Train && cfg.max_goals > 0 {
        goals.truncate(cfg.max_goals);
    }
    let objects = match objects {
        Some(o) => o,
        None => objects_of(&goals)?,
    };
    let mut tasks = Vec::with_capacity(goals.len());
    for (g, cluster) in goals {
        tasks.push(FpmTask {
            object: objects[&g.object].clone(),
            goal: g.grasp,
            name: format!("{} candidate {} ({})", g.object, g.candidate, g.part),
            cluster,
        });
    }
    Ok(tasks)
}

/// The non-tensor part of an expert checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct FpmState {
    iteration: usize,
    env_steps: u64,
    norm: RunningNorm,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    value_norm: Option<RunningNorm>,
    rng: RngState,
    runner: FpmRunnerState,
    /// The curricula: tolerance multiplier, goal level and their success windows.
    #[serde(flatten)]
    curricula: CurriculumState,
}

/// Replaces `ac`'s networks and normalisers by the final policy of the finished expert run `from`
/// (`init_from`); a run whose networks have other widths is refused naming `init_from`.
fn start_from(ac: &mut ActorCritic, cfg: &FpmConfig, from: &Path, source: &str) -> Result<()> {
    let src = super::FpmExpert::load(from)
        .map_err(|e| bad(source, "init_from", format!("{}: {e}", from.display())))?;
    if src.cfg.ppo.hidden != cfg.ppo.hidden {
        return Err(bad(
            source,
            "init_from",
            format!(
                "{} has hidden widths {:?}, this config {:?}",
                from.display(),
                src.cfg.ppo.hidden,
                cfg.ppo.hidden
            ),
        ));
    }
    // The source's value normaliser where both normalise values, a fresh one (this config's)
    // where only this one does.
    let fresh = ac.value_norm.take();
    *ac = src.ac;
    let carried = ac.value_norm.take();
    ac.value_norm = fresh.map(|f| carried.unwrap_or(f));
    Ok(())
}

/// Whether a resume may go on under `cfg` although the run's `config.toml` (`was`) differs: only
/// if `iterations` is the one field that differs and is not below the newest checkpoint
/// (`newest`). Nothing in training depends on the cap but where the loop stops (the learning
/// rate adapts to the KL, the checkpoints and validations fall on fixed multiples), so an
/// extended run ends bit-identical to one made with the larger cap from the start.
fn extend_iterations(
    was: &str,
    cfg: &FpmConfig,
    source: &str,
    cfg_path: &Path,
    newest: usize,
) -> Result<()> {
    let other = || TrainError::RunDir {
        path: cfg_path.to_path_buf(),
        message: format!("the run was made by another config than {source}"),
    };
    let mut before: FpmConfig = toml::from_str(was).map_err(|_| other())?;
    let old = before.iterations;
    before.iterations = cfg.iterations;
    if before != *cfg {
        return Err(other());
    }
    if cfg.iterations < newest {
        return Err(bad(
            source,
            "iterations",
            format!(
                "{} is below the run's newest checkpoint (iteration {newest} of {}); a run can \
                 be extended, not shortened",
                cfg.iterations,
                cfg_path.display()
            ),
        ));
    }
    println!(
        "extending the run from {old} to {} iterations (only `iterations` differs from {})",
        cfg.iterations,
        cfg_path.display()
    );
    Ok(())
}

/// Trains and evaluates one expert into `out`; prints progress every `report_every` iterations.
/// With `resume`, continues from the newest checkpoint in `out` (whose `config.toml` must be
/// `cfg`, or differ only by a larger `iterations`: the run is then extended and `config.toml`
/// rewritten), and the run ends bit-identical to one never stopped.
pub fn run_fpm(
    cfg: &FpmConfig,
    source: &str,
    out: &Path,
    report_every: usize,
    resume: bool,
) -> Result<()> {
    let hand_path = asset_path(&cfg.env.hand_urdf);
    let hand = Arc::new(HandModel::from_urdf_file(&hand_path)?);
    let tasks = cfg
        .goal_curriculum
        .ordered(load_tasks(cfg, source)?, &hand, &cfg.env, source)?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let text = toml::to_string(cfg).map_err(|e| bad(source, "(toml)", e.to_string()))?;
    let cfg_path = out.join("config.toml");
    let ckpts = out.join("checkpoints");
    let latest = numbered_folders(&ckpts, "iter-")?.last().copied();
    if let Some(newest) = latest.filter(|_| resume) {
        let was = std::fs::read_to_string(&cfg_path).map_err(io(&cfg_path))?;
        if was != text {
            extend_iterations(&was, cfg, source, &cfg_path, newest)?;
            write_atomic(&cfg_path, text.as_bytes())?;
        }
    } else {
        write_atomic(&cfg_path, text.as_bytes())?;
    }
    let arm = Arc::new(ArmModel::from_urdf_file(&asset_path(&cfg.env.arm_urdf))?);
    let mut runner = FpmRunner::build(&cfg.env, &hand, &arm, cfg.ppo.num_envs, cfg.seed)?;
    // The validation and the final evaluation run on envs of their own (each episode is a fresh
    // reset, so the figures do not depend on which envs run them), placed by `eval_object_region`.
    let eval_env = cfg.eval_env();
    let n_eval = (tasks.len() * cfg.eval_episodes).clamp(1, cfg.ppo.num_envs);
    let mut evaluator = FpmRunner::build(&eval_env, &hand, &arm, n_eval, cfg.seed)?;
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
    let (mut first, mut env_steps) = (1usize, 0u64);
    let mut curricula = CurriculumState::start(&cfg.tolerance);
    let mut lines: Vec<serde_json::Value> = Vec::new();
    match latest.filter(|_| resume) {
        Some(it) => {
            let dir = ckpts.join(format!("iter-{it:06}"));
            load_checkpoint(&dir.join("model.safetensors"), &mut ac, Some(&mut adam))?;
            let sp = dir.join("state.json");
            let bytes = std::fs::read(&sp).map_err(io(&sp))?;
            let st: FpmState = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
                path: sp.clone(),
                message: format!("not an FPM expert state: {e}"),
            })?;
            ac.norm = st.norm;
            if let Some(v) = st.value_norm {
                ac.value_norm = Some(v);
            }
            rng = st.rng.restore(&sp)?;
            curricula = st.curricula;
            let active = cfg
                .goal_curriculum
                .active(curricula.goal_level, tasks.len());
            runner.restore(st.runner, &tasks[..active])?;
            first = st.iteration + 1;
            env_steps = st.env_steps;
            // The metrics up to the checkpoint; later lines came from the killed process.
            let text = std::fs::read_to_string(&metrics).unwrap_or_default();
            for l in text.lines() {
                match serde_json::from_str::<serde_json::Value>(l) {
                    Ok(v)
                        if v["iteration"]
                            .as_u64()
                            .is_some_and(|i| i as usize <= st.iteration) =>
                    {
                        lines.push(v)
                    }
                    _ => break,
                }
            }
            println!("resuming at iteration {first} from {}", dir.display());
        }
        None => {
            if ckpts.exists() {
                std::fs::remove_dir_all(&ckpts).map_err(io(&ckpts))?;
            }
            if let Some(from) = &cfg.init_from {
                start_from(&mut ac, cfg, from, source)?;
                println!("starting from the final policy of {}", from.display());
            }
        }
    }
    let mut kept = String::new();
    for l in &lines {
        kept += &format!("{l}\n");
    }
    write_atomic(&metrics, kept.as_bytes())?;
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(&metrics)
        .map_err(io(&metrics))?;
    let t0 = Instant::now();
    println!(
        "FPM expert: {} goals on {} envs, {} iterations ({} env steps)",
        tasks.len(),
        cfg.ppo.num_envs,
        cfg.iterations,
        cfg.iterations * cfg.ppo.num_envs * cfg.ppo.rollout_steps
    );
    let result = with_threads(cfg.threads, |par| -> Result<FpmEval> {
        for it in first..=cfg.iterations {
            runner.set_reward(ToleranceCurriculum::scaled(
                &cfg.env.reward,
                curricula.tolerance,
            ));
            // The curriculum's goals are a prefix of `tasks`, so an env's goal index stays valid
            // when the level goes up mid-episode.
            let active = cfg
                .goal_curriculum
                .active(curricula.goal_level, tasks.len());
            let m = fpm_iteration(
                &mut runner,
                &mut ac,
                &mut adam,
                &mut buf,
                &tasks[..active],
                &mut rng,
                &cfg.ppo,
                it,
                &mut env_steps,
                par,
            )?;
            let mut line =
                serde_json::to_value(&m).map_err(|e| bad(source, "(metrics)", e.to_string()))?;
            if cfg.validate_every > 0 && it % cfg.validate_every == 0 {
                let v =
                    evaluator.evaluate(&mut ac, &tasks, cfg.eval_episodes, VALIDATION_SEED, par)?;
                let (ok, n, factor) = (
                    v.total_successes(),
                    v.total_episodes(),
                    v.mean_last_min_factor,
                );
                line["validation_success"] = v.success_rate().into();
                line["validation_min_factor"] = factor.into();
                println!(
                    "it {it:>5}  validation (mean action): {ok}/{n} success, last-step min factor {factor:.3}"
                );
            }
            if !cfg.tolerance.is_off() {
                line["tolerance"] = f64::from(curricula.tolerance).into();
            }
            if !cfg.goal_curriculum.is_off() {
                line["goal_level"] = curricula.goal_level.into();
                line["active_goals"] = active.into();
            }
            match curricula.after_iteration(
                &cfg.tolerance,
                &cfg.goal_curriculum,
                m.episodes as f64,
                m.success_rate.unwrap_or(0.0),
            ) {
                Some(CurriculumStep::Tightened(t)) => {
                    println!("it {it:>5}  tolerances tightened: {t:.3} × ε")
                }
                Some(CurriculumStep::Level(l)) => println!(
                    "it {it:>5}  goal curriculum: level {l}, {} of {} goals; tolerances back to {:.3} × ε",
                    cfg.goal_curriculum.active(l, tasks.len()),
                    tasks.len(),
                    curricula.tolerance
                ),
                None => {}
            }
            writeln!(file, "{line}").map_err(io(&metrics))?;
            file.flush().map_err(io(&metrics))?;
            lines.push(line);
            if (cfg.checkpoint_every > 0 && it % cfg.checkpoint_every == 0) || it == cfg.iterations
            {
                let state = FpmState {
                    iteration: it,
                    env_steps,
                    norm: ac.norm.clone(),
                    value_norm: ac.value_norm.clone(),
                    rng: RngState::of(&rng),
                    runner: runner.state(),
                    curricula: curricula.clone(),
                };
                let threads = rayon::current_num_threads();
                commit_folder(
                    &ckpts,
                    &format!("iter-{it:06}"),
                    cfg.keep_checkpoints.max(1),
                    &|tmp| {
                        save_checkpoint(
                            &tmp.join("model.safetensors"),
                            &ac,
                            Some(&adam),
                            cfg,
                            threads,
                        )?;
                        let json = serde_json::to_vec(&state).expect("state serialises");
                        write_atomic(&tmp.join("state.json"), &json)
                    },
                )?;
            }
            if it % report_every.max(1) == 0 || it == cfg.iterations {
                let recent: Vec<&serde_json::Value> =
                    lines.iter().rev().take(report_every.max(1)).collect();
                let (eps, succ) = recent.iter().fold((0.0, 0.0), |(e, s), l| {
                    let k = l["episodes"].as_f64().unwrap_or(0.0);
                    (e + k, s + k * l["success_rate"].as_f64().unwrap_or(0.0))
                });
                println!(
                    "it {it:>5}  steps {:>9}  episodes {:>4}  success {:>5.1}%  step reward {:.3}  min factor {:.3}  errors {:.3} m {:.2} rad {:.2} rad  lr {:.1e}  {:.0} s",
                    env_steps,
                    eps,
                    if eps > 0.0 { 100.0 * succ / eps } else { 0.0 },
                    m.step_reward,
                    m.step_min_factor,
                    m.step_errors[0],
                    m.step_errors[1],
                    m.step_errors[2],
                    m.update.learning_rate,
                    t0.elapsed().as_secs_f64()
                );
            }
        }
        let _ =
            crate::plot::learning_curve(&out.join("learning_curve.png"), "FPM expert", &lines, 10);
        evaluator.evaluate(&mut ac, &tasks, cfg.eval_episodes, FINAL_EVAL_SEED, par)
    })??;
    let (ok, n, factor) = (
        result.total_successes(),
        result.total_episodes(),
        result.mean_last_min_factor,
    );
    let eval = eval_json(&tasks, &result, env_steps);
    let path = out.join("eval.json");
    write_atomic(
        &path,
        serde_json::to_string_pretty(&eval)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    println!(
        "eval (mean action): {ok}/{n} = {:.1}% success, mean last-step min factor {factor:.3} ({:.0} s)",
        100.0 * ok as f64 / n.max(1) as f64,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `eval.json`: the totals, every goal's successes and, for an expert on clusters, each
/// cluster's (for SE against MoE on the same goals, paper Table II).
fn eval_json(tasks: &[FpmTask], e: &FpmEval, env_steps: u64) -> serde_json::Value {
    let per_goal: Vec<serde_json::Value> = tasks
        .iter()
        .zip(&e.successes)
        .map(|(t, &ok)| {
            serde_json::json!({
                "goal": t.name,
                "cluster": t.cluster,
                "successes": ok,
                "episodes": e.episodes,
            })
        })
        .collect();
    let mut per_cluster: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
    for (t, &ok) in tasks.iter().zip(&e.successes) {
        if let Some(k) = t.cluster {
            let c = per_cluster.entry(k).or_default();
            *c = (c.0 + ok, c.1 + e.episodes);
        }
    }
    let per_cluster: Vec<serde_json::Value> = per_cluster
        .into_iter()
        .map(|(k, (ok, n))| {
            serde_json::json!({
                "cluster": k,
                "successes": ok,
                "episodes": n,
                "success_rate": ok as f64 / n.max(1) as f64,
            })
        })
        .collect();
    serde_json::json!({
        "goals": tasks.len(),
        "episodes": e.total_episodes(),
        "successes": e.total_successes(),
        "success_rate": e.success_rate(),
        "mean_last_min_factor": e.mean_last_min_factor,
        "env_steps": env_steps,
        "per_goal": per_goal,
        "per_cluster": per_cluster,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_committed_expert_configs_parse() {
        for name in [
            "fpm-expert.toml",
            "fpm-expert-sum.toml",
            "fpm-one-goal.toml",
            "fpm-cluster.toml",
            "fpm-cluster-curriculum.toml",
            "fpm-cluster-from-one-goal.toml",
        ] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../assets/configs")
                .join(name);
            let text = std::fs::read_to_string(&path).unwrap();
            let cfg = FpmConfig::from_toml_str(&text, name).unwrap();
            assert!(cfg.iterations > 0, "{name}");
            if name == "fpm-cluster-curriculum.toml" {
                assert_eq!(cfg.goal_curriculum.levels, [1, 2, 4, 8, 17]);
            }
            if name == "fpm-cluster-from-one-goal.toml" {
                assert_eq!(cfg.goal_curriculum.levels, [1, 2, 4, 8, 18]);
            }
        }
    }

    #[test]
    fn grasp_only_ppo_options_are_refused_naming_their_field() {
        let base = "goals = \"g.json\"\niterations = 10\n[ppo]\n";
        assert!(FpmConfig::from_toml_str(base, "f.toml").is_ok());
        for (line, field) in [
            (
                "lift_height_start = 0.08\nlift_ramp_steps = 100",
                "ppo.lift_height_start",
            ),
            ("lr_min_explore = 1e-5", "ppo.lr_min_explore"),
            ("std_final = 0.2\nstd_anneal_steps = 100", "ppo.std_final"),
            ("start_jitter = [0.01, 3.0]", "ppo.start_jitter"),
        ] {
            let e = FpmConfig::from_toml_str(&format!("{base}{line}\n"), "f.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(field) && e.contains("f.toml"), "{e}");
        }
    }
}
