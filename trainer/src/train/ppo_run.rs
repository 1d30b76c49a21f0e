//! `unidex train` for a state-based PPO policy: collect → advantages → minibatch epochs, with
//! checkpoints between episodes, resume, metrics and a final evaluation.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::Split;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};

use super::run_dir::{RngState, RunDir, TrainState, STATE_FORMAT, STATE_VERSION};
use super::runner_file::{restore_runner_from, save_runner_into};
use super::selection::{self, Selection};
use super::TrainConfig;
use crate::nn::Adam;
use crate::ppo::{ppo_update, ActorCritic, LrFloor, PpoConfig, RolloutBuffer, UpdateStats};
use crate::runner::{EnvRunner, EpisodeStats, MeanAction, TaskOutcome};
use crate::tasks::{split_name, TaskSet, EVAL_SPLITS};
use crate::{Result, TrainError};

/// One iteration's numbers, as written to `metrics.jsonl` and shown by the progress bar.
#[derive(Clone, Debug, Serialize)]
pub struct IterationMetrics {
    /// Iterations completed (1-based).
    pub iteration: usize,
    /// Control steps collected so far.
    pub env_steps: u64,
    /// Success rate (at the last step) of the episodes that ended in this iteration (`null` if
    /// none ended).
    pub success_rate: Option<f64>,
    /// Sticky success rate (at some step) of those episodes.
    pub sticky_success_rate: Option<f64>,
    /// Mean total reward of those episodes.
    pub episode_reward: Option<f64>,
    /// Mean per-step reward of this rollout.
    pub step_reward: f64,
    /// The PPO update.
    #[serde(flatten)]
    pub update: UpdateStats,
    /// Control steps per second of this iteration (collection + update; informational).
    pub steps_per_s: f64,
    /// Seconds of this iteration spent in the simulator (env steps and resets; informational).
    pub sim_s: f64,
    /// Seconds spent in the rollout's policy forward passes and sampling (informational).
    pub policy_s: f64,
    /// Seconds spent in the PPO update (advantages and minibatch epochs; informational).
    pub update_s: f64,
    /// The lift height (m) of the episodes this rollout started, with the lift-target curriculum
    /// (`ppo.lift_height_start`); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lift_height: Option<f32>,
    /// The learning-rate floor this update used, with `ppo.lr_min_explore` (`lr_min_explore`
    /// until the switch, `lr_min` after it); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lr_floor: Option<f32>,
    /// The KL target this update used, with `ppo.desired_kl_final`; absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kl_target: Option<f32>,
    /// The discount this iteration used, with `ppo.gamma_final`; absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f32>,
    /// The mean-action success on the validation episodes of snapshot selection, at the
    /// iterations that validate (`train.select_every`); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation_success: Option<f64>,
}

/// Receives progress (the CLI draws a progress bar; tests ignore it).
pub trait Progress: Send {
    /// Called once before the first iteration with the iteration to start from and the total.
    fn start(&mut self, _first: usize, _total: usize) {}
    /// Called after every iteration.
    fn iteration(&mut self, _m: &IterationMetrics) {}
    /// A free-form message (checkpoint written, evaluation started).
    fn message(&mut self, _text: &str) {}
}

/// Ignores progress.
pub struct Quiet;
impl Progress for Quiet {}

/// Success per split after training.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct SplitResult {
    /// Split name.
    pub split: String,
    /// Episodes run.
    pub episodes: usize,
    /// Successful episodes: the object within λ_0 of the lift target at the last step (sec. 5.1).
    pub successes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// Episodes whose object was within λ_0 of the target at some step (the released code's
    /// sticky success).
    #[serde(default)]
    pub sticky_successes: usize,
    /// `sticky_successes / episodes`.
    #[serde(default)]
    pub sticky_success_rate: f64,
    /// Mean episode reward.
    pub mean_reward: f64,
    /// The same counts per object category, by name (empty in files written before they were
    /// recorded, and for the students' evaluations).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub categories: Vec<CategoryResult>,
}

impl SplitResult {
    /// The row of `split` from its episode counts (no per-category rows).
    pub fn of(split: Split, st: &EpisodeStats) -> Self {
        SplitResult {
            split: split_name(split).into(),
            episodes: st.episodes,
            successes: st.successes,
            success_rate: st.success_rate(),
            sticky_successes: st.sticky_successes,
            sticky_success_rate: st.sticky_success_rate(),
            mean_reward: st.mean_reward(),
            categories: Vec::new(),
        }
    }
}

/// One object category's episodes within an evaluated split.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct CategoryResult {
    /// Category name (`box`, `mug`, …; user meshes have their own).
    pub category: String,
    /// Episodes run.
    pub episodes: usize,
    /// Of those, successful at the last step.
    pub successes: usize,
    /// Of those, successful at some step (sticky).
    pub sticky_successes: usize,
}

impl CategoryResult {
    /// `successes / episodes` (0 without episodes).
    pub fn success_rate(&self) -> f64 {
        self.successes as f64 / self.episodes.max(1) as f64
    }
}

/// Groups `outcomes` (one per task of `set`, in task order) by the category of each task's
/// object, in category-name order.
pub fn category_rows(set: &TaskSet, outcomes: &[TaskOutcome]) -> Vec<CategoryResult> {
    let mut by: std::collections::BTreeMap<&str, CategoryResult> = Default::default();
    for (task, o) in set.tasks.iter().zip(outcomes) {
        let name = set.objects[task.object].category.as_str();
        let row = by.entry(name).or_insert_with(|| CategoryResult {
            category: name.to_string(),
            episodes: 0,
            successes: 0,
            sticky_successes: 0,
        });
        row.episodes += 1;
        row.successes += o.success as usize;
        row.sticky_successes += o.sticky as usize;
    }
    by.into_values().collect()
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct TrainSummary {
    /// Iterations completed.
    pub iterations: usize,
    /// Control steps collected.
    pub env_steps: u64,
    /// Training seconds (summed over resumed pieces).
    pub wall_s: f64,
    /// Per-split evaluation, when enabled.
    pub eval: Vec<SplitResult>,
    /// The best validated snapshot so far, with `train.select_every` (evaluated and reported when
    /// the run completes; without selection the last policy is).
    pub selected: Option<super::selection::Validation>,
    /// Control steps of the validation episodes (0 without selection; not in `env_steps`).
    pub validation_env_steps: u64,
}

/// Loads the hand model named by the env config.
pub fn load_hand(cfg: &TrainConfig) -> Result<Arc<HandModel>> {
    let urdf = asset_path(&cfg.env.hand_urdf);
    let text = std::fs::read_to_string(&urdf).map_err(|source| TrainError::Io {
        path: urdf.clone(),
        source,
    })?;
    Ok(Arc::new(HandModel::from_urdf_str(&text, &urdf)?))
}

/// The thread policy for matrix products with `threads` workers.
pub fn par_for(threads: usize) -> Par {
    if threads <= 1 {
        Par::Seq
    } else {
        Par::rayon(threads)
    }
}

/// Runs `f` in a rayon pool of `threads` workers (0: one per core).
pub fn with_threads<T: Send>(threads: usize, f: impl FnOnce(Par) -> T + Send) -> Result<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| TrainError::InvalidNetwork(format!("thread pool: {e}")))?;
    let n = pool.current_num_threads();
    Ok(pool.install(|| f(par_for(n))))
}

/// A fresh actor-critic and Adam for `cfg` (initialised from the run seed's `init` stream).
pub fn fresh_model(cfg: &TrainConfig) -> (ActorCritic, Adam) {
    let mut init = ChaCha8Rng::seed_from_u64(cfg.seed);
    init.set_stream(1);
    let ac = ActorCritic::new(OBS_DIM, ACTION_DIM, &cfg.ppo, &mut init);
    let mut adam = Adam::new(cfg.ppo.learning_rate);
    adam.max_grad_norm = Some(cfg.ppo.max_grad_norm);
    (ac, adam)
}

/// Where a PPO loop stands between iterations: the counters a checkpoint's `state.json` holds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PpoClock {
    /// Iterations completed.
    pub iteration: usize,
    /// Control steps collected so far (summed over envs).
    pub env_steps: u64,
    /// Seconds of training so far (informational; never feeds a result).
    pub wall_s: f64,
    /// The learning-rate floor's state (`ppo.lr_min_explore`).
    pub lr_floor: LrFloor,
}

impl PpoClock {
    /// The counters of a checkpoint.
    pub fn of(state: &TrainState) -> Self {
        PpoClock {
            iteration: state.iteration,
            env_steps: state.env_steps,
            wall_s: state.wall_s,
            lr_floor: state.lr_floor,
        }
    }
}

/// One PPO iteration (sec. 4.1): collect `cfg.rollout_steps` steps of every env of `runner` on tasks
/// of `set`, then the clipped-surrogate update; advances `clock` and returns the iteration's metrics.
#[allow(clippy::too_many_arguments)]
pub fn ppo_iteration(
    runner: &mut EnvRunner,
    ac: &mut ActorCritic,
    adam: &mut Adam,
    buf: &mut RolloutBuffer,
    set: &TaskSet,
    rng: &mut ChaCha8Rng,
    cfg: &PpoConfig,
    clock: &mut PpoClock,
    par: Par,
) -> Result<IterationMetrics> {
    let t0 = Instant::now();
    let lift_height = runner.lift_height_at(cfg, clock.env_steps);
    runner.set_lift_height(lift_height);
    // The settings scheduled from the success switch and the env steps (the discount also
    // bootstraps the rollout's time-limit ends).
    let scheduled = cfg.scheduled(&clock.lr_floor, clock.env_steps);
    let st: EpisodeStats = runner.collect(ac, set, buf, rng, &scheduled, par)?;
    let step_reward = buf.rewards.iter().map(|&r| r as f64).sum::<f64>() / buf.rewards.len() as f64;
    let t_update = Instant::now();
    let update = ppo_update(ac, adam, buf, &scheduled, rng, par)?;
    clock.iteration += 1;
    clock.env_steps += st.env_steps as u64;
    let act_dim = ac.log_std.value.as_slice().len();
    if let Some(caps) = cfg.std_cap_at(clock.lr_floor.switched_at, clock.env_steps, act_dim) {
        ac.cap_std(&caps);
    }
    let update_s = t_update.elapsed().as_secs_f64();
    clock
        .lr_floor
        .observe(cfg, st.episodes, st.sticky_successes, clock.env_steps);
    let dt = t0.elapsed().as_secs_f64();
    clock.wall_s += dt;
    Ok(IterationMetrics {
        iteration: clock.iteration,
        env_steps: clock.env_steps,
        success_rate: (st.episodes > 0).then(|| st.success_rate()),
        sticky_success_rate: (st.episodes > 0).then(|| st.sticky_success_rate()),
        episode_reward: (st.episodes > 0).then(|| st.mean_reward()),
        step_reward,
        update,
        steps_per_s: st.env_steps as f64 / dt.max(1e-9),
        sim_s: st.sim_s,
        policy_s: st.policy_s,
        update_s,
        lift_height,
        lr_floor: cfg.lr_min_explore.map(|_| scheduled.lr_min),
        kl_target: cfg.desired_kl_final.map(|_| scheduled.desired_kl),
        gamma: cfg.gamma_final.map(|_| scheduled.gamma),
        validation_success: None,
    })
}

/// Appends one iteration's metrics to the run's `metrics.jsonl`, with the training seconds so far.
pub fn log_iteration(run: &RunDir, m: &IterationMetrics, wall_s: f64) -> Result<()> {
    let mut line = serde_json::to_value(m).expect("metrics serialise");
    line["wall_s"] = serde_json::json!(wall_s);
    run.append_metrics(&line)
}

/// Writes a complete checkpoint of a PPO loop: networks, Adam, the normaliser, the RNG position,
/// `clock` and, when an env is in mid-episode or episodes are desynchronised, the runner's
/// per-env episode state ([`super::runner_file`]); keeps the newest `cfg.train.keep_checkpoints`.
pub fn save_ppo_checkpoint(
    run: &RunDir,
    ac: &ActorCritic,
    adam: &Adam,
    rng: &ChaCha8Rng,
    clock: PpoClock,
    cfg: &TrainConfig,
    runner: &EnvRunner,
) -> Result<std::path::PathBuf> {
    save_ppo_checkpoint_with(run, ac, adam, rng, clock, cfg, &|dir| {
        save_runner_into(dir, runner, cfg.ppo.desync_episodes)
    })
}

/// [`save_ppo_checkpoint`] with `extra` files written into the checkpoint folder before it is
/// renamed into place ([`RunDir::save_with`]).
pub(super) fn save_ppo_checkpoint_with(
    run: &RunDir,
    ac: &ActorCritic,
    adam: &Adam,
    rng: &ChaCha8Rng,
    clock: PpoClock,
    cfg: &TrainConfig,
    extra: &dyn Fn(&Path) -> Result<()>,
) -> Result<std::path::PathBuf> {
    let state = train_state(ac, rng, clock);
    run.save_with(ac, adam, &state, cfg, cfg.train.keep_checkpoints, extra)
}

/// The `state.json` of a PPO loop at `clock`.
/// The `state.json` of a PPO checkpoint of `ac` after `clock`, with `rng`'s position.
pub fn train_state(ac: &ActorCritic, rng: &ChaCha8Rng, clock: PpoClock) -> TrainState {
    TrainState {
        format: STATE_FORMAT.into(),
        version: STATE_VERSION,
        iteration: clock.iteration,
        env_steps: clock.env_steps,
        wall_s: clock.wall_s,
        norm: ac.norm.clone(),
        value_norm: ac.value_norm.clone(),
        rng: RngState::of(rng),
        lr_floor: clock.lr_floor,
    }
}

/// Trains a PPO policy as `cfg` says, in `run_dir`. With `resume`, continues from the newest complete
/// checkpoint there (the run's `config.toml` must equal `cfg`); without it, the folder must not hold
/// checkpoints yet. Stops after `stop_after` iterations in this call when given (used to simulate a
/// killed run in tests), else runs to `cfg.train.iterations` and evaluates.
pub fn train_ppo(
    cfg: &TrainConfig,
    run_dir: &Path,
    resume: bool,
    stop_after: Option<usize>,
    progress: &mut dyn Progress,
) -> Result<TrainSummary> {
    let cfg = cfg.clone();
    with_threads(cfg.threads, move |par| {
        train_inner(&cfg, run_dir, resume, stop_after, progress, par)
    })?
}

fn train_inner(
    cfg: &TrainConfig,
    root: &Path,
    resume: bool,
    stop_after: Option<usize>,
    progress: &mut dyn Progress,
    par: Par,
) -> Result<TrainSummary> {
    let run = RunDir::new(root);
    let existing = run.checkpoint_iterations()?;
    if !resume && !existing.is_empty() {
        return Err(TrainError::RunDir {
            path: root.to_path_buf(),
            message:
                "already holds checkpoints: pass --resume to continue it, or choose another --out"
                    .into(),
        });
    }
    if resume && run.config_path().exists() {
        let old = run.load_config()?;
        if &old != cfg {
            return Err(TrainError::RunDir {
                path: run.config_path(),
                message: "the run was started with a different config; resume with the same one"
                    .into(),
            });
        }
    }
    run.init(cfg)?;
    let source = run.config_path().display().to_string();
    let model = load_hand(cfg)?;
    let mut train_set = cfg.tasks.build(Split::Train, &source)?;
    let mut encoder = if cfg.geometry.enabled {
        progress.message("geometry: point-cloud autoencoder");
        let mut ae = super::geometry_encoder(cfg, &run, model.clone(), &train_set, par)?;
        train_set.features = Some(super::task_features(
            &mut ae,
            cfg,
            model.clone(),
            &train_set,
            par,
        )?);
        Some(ae)
    } else {
        None
    };

    let (mut ac, mut adam) = fresh_model(cfg);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(2);
    let mut clock = PpoClock::default();
    let mut resumed_from = None;
    if resume {
        if let Some((st, dir)) = run.restore_latest(&mut ac, &mut adam)? {
            rng = st.rng.restore(&dir)?;
            clock = PpoClock::of(&st);
            progress.message(&format!("resumed from {}", dir.display()));
            resumed_from = Some(dir);
        }
        run.truncate_metrics(clock.iteration)?;
    } else if run.metrics_path().exists() {
        run.truncate_metrics(0)?;
    }

    let mut selection = Selection::open(&run, cfg, &train_set, resume)?;
    let mut runner = EnvRunner::new(cfg.ppo.num_envs, &cfg.env, model.clone());
    if let Some(dir) = &resumed_from {
        restore_runner_from(dir, &mut runner, &train_set)?;
    }
    let mut buf = RolloutBuffer::new(cfg.ppo.rollout_steps, cfg.ppo.num_envs, OBS_DIM, ACTION_DIM);
    let total = cfg.train.iterations;
    let end = stop_after.map_or(total, |s| (clock.iteration + s).min(total));
    progress.start(clock.iteration, total);
    let warm = &cfg.warm_start;
    let warm_iterations = if warm.enabled() {
        warm.rounds * cfg.iterations_per_episode()
    } else {
        0
    };
    if warm.enabled() && clock.iteration == 0 {
        adam.lr = warm.learning_rate;
    }
    let mut warm_state = super::WarmStart::open(cfg, run.latest()?.as_deref(), clock.iteration)?;
    while clock.iteration < end {
        if clock.iteration < warm_iterations {
            let state = warm_state.as_mut().expect("warm-start state");
            super::warm_start_step(
                &run,
                &mut runner,
                &mut ac,
                &mut adam,
                &train_set,
                state,
                cfg,
                &mut clock,
                &mut rng,
                progress,
                par,
            )?;
            let iteration = clock.iteration;
            if iteration.is_multiple_of(cfg.train.checkpoint_every) || iteration == total {
                super::save_warm_checkpoint(&run, &ac, &adam, &rng, clock, cfg, state)?;
            }
            continue;
        }
        if warm_iterations > 0 && clock.iteration == warm_iterations {
            // PPO takes over from the imitated policy: its own learning rate, fresh Adam moments,
            // and the exploration σ of the warm-start config.
            let (_, fresh) = fresh_model(cfg);
            adam = fresh;
            ac.set_std(warm.ppo_std);
            progress.message("warm start done: PPO takes over");
        }
        let mut m = ppo_iteration(
            &mut runner,
            &mut ac,
            &mut adam,
            &mut buf,
            &train_set,
            &mut rng,
            &cfg.ppo,
            &mut clock,
            par,
        )?;
        if let Some(sel) = selection
            .as_mut()
            .filter(|_| selection::due(cfg, clock.iteration))
        {
            // Before the checkpoint: a kill in between re-validates this snapshot on resume.
            let state = train_state(&ac, &rng, clock);
            let v = sel.validate(
                &run,
                cfg,
                &mut ac,
                None,
                encoder.as_mut(),
                model.clone(),
                &state,
                par,
            )?;
            m.validation_success = Some(v.success_rate());
            let best = sel.best().expect("a validated snapshot");
            progress.message(&format!(
                "validation at iteration {}: {}/{} (best: iteration {}, {}/{})",
                v.iteration, v.successes, v.episodes, best.iteration, best.successes, best.episodes
            ));
        }
        log_iteration(&run, &m, clock.wall_s)?;
        progress.iteration(&m);
        let iteration = clock.iteration;
        if iteration.is_multiple_of(cfg.train.checkpoint_every) || iteration == total {
            save_ppo_checkpoint(&run, &ac, &adam, &rng, clock, cfg, &runner)?;
        }
    }
    let PpoClock {
        iteration,
        env_steps,
        wall_s,
        ..
    } = clock;
    if iteration == total {
        let curve = run.root.join("learning_curve.png");
        crate::plot::learning_curve(&curve, "PPO", &run.read_metrics()?, 4)?;
    }
    let selected = selection.as_ref().and_then(Selection::best);
    let validation_steps = selection::validation_env_steps(cfg, iteration);
    if iteration == total {
        if let Some((v, dir)) = selection
            .as_ref()
            .map(|_| selection::load_best(&run))
            .transpose()?
            .flatten()
        {
            // The run's policy is the selected snapshot from here on.
            RunDir::load_from(&dir, &mut ac, None)?;
            progress.message(&format!(
                "selected the snapshot of iteration {} ({}/{} validation episodes)",
                v.iteration, v.successes, v.episodes
            ));
        }
    }
    let mut eval = Vec::new();
    if iteration == total && cfg.train.evaluate {
        progress.message("evaluating on the three splits");
        eval = evaluate_splits(
            cfg,
            &mut ac,
            encoder.as_mut(),
            &train_set,
            model,
            &source,
            par,
        )?;
        let note = selected.map(|v| selection::selection_note(&v, validation_steps));
        write_eval(&run, &eval, note.as_deref())?;
    }
    Ok(TrainSummary {
        iterations: iteration,
        env_steps,
        wall_s,
        eval,
        selected,
        validation_env_steps: validation_steps,
    })
}

/// Evaluates the mean-action policy of `ac` on the train objects (fresh rotations), unseen objects of
/// the seen categories, and unseen categories; with `encoder`, every task gets its geometry feature.
pub fn evaluate_splits(
    cfg: &TrainConfig,
    ac: &mut ActorCritic,
    mut encoder: Option<&mut crate::geometry::PointCloudAe>,
    train_set: &TaskSet,
    model: Arc<HandModel>,
    source: &str,
    par: Par,
) -> Result<Vec<SplitResult>> {
    let n = cfg.eval_envs();
    let mut out = Vec::new();
    for split in EVAL_SPLITS {
        let mut set = cfg.tasks.eval_set(split, train_set, source)?;
        if let Some(ae) = encoder.as_deref_mut() {
            set.features = Some(super::task_features(ae, cfg, model.clone(), &set, par)?);
        }
        let mut runner = EnvRunner::new(n.min(set.tasks.len()), &cfg.env, model.clone());
        let (st, outcomes) = runner.evaluate_tasks(&mut MeanAction { ac, par }, &set)?;
        out.push(SplitResult {
            categories: category_rows(&set, &outcomes),
            ..SplitResult::of(split, &st)
        });
    }
    Ok(out)
}

/// The evaluation as a markdown table (the layout of Table 1): `success` is the object at the
/// lift target at the episode's last step (the figure reported everywhere), `sticky` at some step.
pub fn eval_markdown(eval: &[SplitResult]) -> String {
    let mut s = String::from(
        "| split | episodes | success (last step) | sticky (any step) |\n|---|---:|---:|---:|\n",
    );
    for r in eval {
        s.push_str(&format!(
            "| {} | {} | {:.1}% ({}/{}) | {:.1}% ({}/{}) |\n",
            r.split,
            r.episodes,
            100.0 * r.success_rate,
            r.successes,
            r.episodes,
            100.0 * r.sticky_success_rate,
            r.sticky_successes,
            r.episodes
        ));
    }
    s.push_str(
        "\nsuccess: the object within λ_0 of its lift target at the last step (the figure \
         reported); sticky: within λ_0 at some step of the episode (the released code's success).\n",
    );
    if eval.iter().any(|r| !r.categories.is_empty()) {
        s.push_str(
            "\n| split | category | episodes | success (last step) | sticky (any step) |\n\
             |---|---|---:|---:|---:|\n",
        );
        for r in eval {
            for c in &r.categories {
                s.push_str(&format!(
                    "| {} | {} | {} | {:.1}% ({}/{}) | {:.1}% ({}/{}) |\n",
                    r.split,
                    c.category,
                    c.episodes,
                    100.0 * c.success_rate(),
                    c.successes,
                    c.episodes,
                    100.0 * c.sticky_successes as f64 / c.episodes.max(1) as f64,
                    c.sticky_successes,
                    c.episodes
                ));
            }
        }
    }
    s
}

fn write_eval(run: &RunDir, eval: &[SplitResult], note: Option<&str>) -> Result<()> {
    let mut md = eval_markdown(eval);
    md.push_str(note.unwrap_or_default());
    super::run_dir::write_atomic(&run.root.join("eval.md"), md.as_bytes())?;
    let json = serde_json::to_vec_pretty(eval).expect("eval serialises");
    super::run_dir::write_atomic(&run.root.join("eval.json"), &json)
}
