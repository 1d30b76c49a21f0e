//! `unidex diffusion`: demonstrations from a trained state teacher, the DDPM student and a BC
//! baseline trained on them, and all three evaluated on the teacher's splits.
//!
//! Run folder:
//!
//! ```text
//! R/config.toml                  the run's config
//! R/demos/task-TTTT-NN.mcap      successful teacher episodes (mean action), replayable logs
//! R/obs_norm.json                the observation normaliser fitted on the demos
//! R/student.safetensors          the denoiser (live weights + AdamW state), every checkpoint_every
//! R/student_ema.safetensors      its EMA weights (the evaluated student)
//! R/student.udxd                 the EMA student as the runtime's int8 diffusion blob
//! R/student.run.toml             the teacher's config (its env), for `unidex rollout --policy`
//! R/student.golden.json          golden vectors: frames → the int8 sample (bit-exact) and the f32 one
//! R/bc.safetensors               the BC baseline
//! R/dagger.safetensors           the DAgger baseline (with `[dagger] enabled = true`)
//! R/metrics.jsonl                one line per student checkpoint (mean ε loss since the last one)
//! R/eval.json, eval.md           the diffusion student, BC and the teacher per split
//! ```
//!
//! Resumable: a killed run finds its demos (kept when `demos/complete` exists), its last student
//! checkpoint and goes on; each optimiser step draws its minibatch and noise from a ChaCha8 stream
//! keyed by the step, so a resumed run ends bit-identical to an uninterrupted one.

use std::path::{Path, PathBuf};

use faer::Par;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_runtime::diffusion::DiffusionScratch;
use unidex_sim::env::GraspEnv;
use unidex_sim::objects::Split;
use unidex_sim::observation::{layout, ACTION_DIM, GEOMETRY_DIM, OBS_DIM};
use unidex_sim::record::{header_for, EpisodeRecorder};
use unidex_sim::rollout::run_episode;

use super::dagger_baseline::{mlp_actions, mse_step, train_dagger_baseline, DaggerBaselineConfig};
use super::dataset::{read_demos, window, DemoEpisode, ObsNormalizer};
use super::denoiser::{Denoiser, DenoiserConfig};
use super::policy::{ema_decay, ema_update, DiffusionPolicy};
use super::schedule::NoiseSchedule;
use crate::nn::{load_checkpoint, save_checkpoint, Adam, Init, Mlp, Parameters, Tensor};
use crate::runner::{EnvRunner, MeanAction};
use crate::runtime_policy::{CheckpointPolicy, WithGeometry};
use crate::tasks::EVAL_SPLITS;
use crate::train::run_dir::{io, write_atomic};
use crate::train::{eval_markdown, load_hand, with_threads, Progress, RunDir, SplitResult};
use crate::{Result, TrainError};
use unidex_sim::config::asset_path;

/// Which teacher episodes become demonstrations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoConfig {
    /// Successful demonstrations kept per training task (K). Default 5.
    #[serde(default = "five")]
    pub per_task: usize,
    /// Jittered starts tried per training task (stops early once `per_task` succeeded). Default 10.
    #[serde(default = "ten")]
    pub attempts: usize,
    /// Hand start jitter of the attempts: `[shift m, angle °]` (each draw within those bounds).
    /// Default `[0.01, 3.0]`, the evaluation's jitter.
    #[serde(default = "jitter")]
    pub start_jitter: [f32; 2],
    /// Keep failed episodes too (up to `per_task` episodes per task, successful or not). For smoke
    /// configs whose teacher cannot succeed; a distillation result never uses it. Default false.
    #[serde(default)]
    pub keep_failures: bool,
    /// σ of seeded Gaussian noise added to the executed actions (noise injection, DART: Laskey et
    /// al. 2017); the logs then carry the teacher's clean action on `/unidex/teacher_action`, the
    /// label the student learns, so it sees the states off the teacher's own path together with
    /// the corrections. 0 records the plain mean-action rollout. Default 0.
    #[serde(default)]
    pub action_noise: f32,
}

/// The student's optimiser (Diffusion Policy's transformer recipe, smaller by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    /// Optimiser steps. Default 2,000.
    #[serde(default = "two_thousand")]
    pub steps: usize,
    /// Windows per minibatch. Default 256.
    #[serde(default = "two_fifty_six")]
    pub batch: usize,
    /// Peak learning rate (AdamW). Default 1e-4.
    #[serde(default = "lr")]
    pub lr: f32,
    /// AdamW weight decay. Default 1e-3.
    #[serde(default = "wd")]
    pub weight_decay: f32,
    /// Linear warm-up steps before the cosine decay. Default 100.
    #[serde(default = "hundred")]
    pub warmup: usize,
    /// Cap of the EMA decay. Default 0.9999.
    #[serde(default = "ema_max")]
    pub ema_max_decay: f32,
    /// Steps between checkpoints. Default 500.
    #[serde(default = "five_hundred")]
    pub checkpoint_every: usize,
}

/// The behaviour-cloning baseline: an MLP from the current observation to the action, MSE.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcConfig {
    /// Train and evaluate it. Default true.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Hidden widths (ELU). Default [256, 256].
    #[serde(default = "bc_hidden")]
    pub hidden: Vec<usize>,
    /// Adam steps. Default 2,000.
    #[serde(default = "two_thousand")]
    pub steps: usize,
    /// Samples per minibatch. Default 256.
    #[serde(default = "two_fifty_six")]
    pub batch: usize,
    /// Learning rate. Default 1e-3.
    #[serde(default = "bc_lr")]
    pub lr: f32,
}

/// A diffusion distillation run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffusionRunConfig {
    /// The teacher: a run folder of `unidex train` (its tasks and env are this run's).
    pub teacher: PathBuf,
    /// Seed of the initialisation, the demos' start jitter and every draw. Default 1.
    #[serde(default = "one")]
    pub seed: u64,
    /// Worker threads. Default 2.
    #[serde(default = "two")]
    pub threads: usize,
    /// Diffusion steps K, for training and sampling (the release: 10 / 10). Default 10.
    #[serde(default = "ten")]
    pub diffusion_steps: usize,
    /// Sampling steps S ≤ K of the evaluated and exported student, when fewer than K: the
    /// schedule respaced over S evenly spaced of its steps (`NoiseSchedule::respaced`; Nichol &
    /// Dhariwal 2021, sec. 4), so a sample is S denoiser passes; training is unchanged. Not in
    /// the papers (the release samples with all 10). Default: K.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampling_steps: Option<usize>,
    /// Demonstrations.
    #[serde(default)]
    pub demos: DemoConfig,
    /// The denoiser's shapes (T_o, T_p included).
    #[serde(default)]
    pub denoiser: DenoiserConfig,
    /// The student's optimiser.
    #[serde(default)]
    pub optim: OptimConfig,
    /// The BC baseline.
    #[serde(default)]
    pub bc: BcConfig,
    /// The DAgger baseline (off by default).
    #[serde(default)]
    pub dagger: DaggerBaselineConfig,
    /// Also evaluate the exported int8 blob (`R/student.udxd`) through the runtime's sampler on the
    /// same episodes (the `diffusion_runtime` rows). Default true.
    #[serde(default = "yes")]
    pub eval_runtime: bool,
}

fn one() -> u64 {
    1
}
fn two() -> usize {
    2
}
fn five() -> usize {
    5
}
fn ten() -> usize {
    10
}
fn hundred() -> usize {
    100
}
fn two_fifty_six() -> usize {
    256
}
fn five_hundred() -> usize {
    500
}
fn two_thousand() -> usize {
    2000
}
fn jitter() -> [f32; 2] {
    [0.01, 3.0]
}
fn lr() -> f32 {
    1e-4
}
fn wd() -> f32 {
    1e-3
}
fn ema_max() -> f32 {
    0.9999
}
fn yes() -> bool {
    true
}
fn bc_hidden() -> Vec<usize> {
    vec![256, 256]
}
fn bc_lr() -> f32 {
    1e-3
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            per_task: five(),
            attempts: ten(),
            start_jitter: jitter(),
            keep_failures: false,
            action_noise: 0.0,
        }
    }
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            steps: two_thousand(),
            batch: two_fifty_six(),
            lr: lr(),
            weight_decay: wd(),
            warmup: hundred(),
            ema_max_decay: ema_max(),
            checkpoint_every: five_hundred(),
        }
    }
}

impl Default for BcConfig {
    fn default() -> Self {
        Self {
            enabled: yes(),
            hidden: bc_hidden(),
            steps: two_thousand(),
            batch: two_fifty_six(),
            lr: bc_lr(),
        }
    }
}

impl DiffusionRunConfig {
    /// Parses `text` (named `source` in errors) and checks the counts and ranges.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let cfg: DiffusionRunConfig =
            unidex_sim::config_toml::parse_config(text).map_err(|e| TrainError::Config {
                source_name: source.into(),
                field: e.field,
                message: e.message,
            })?;
        let bad = |field: &str, message: &str| {
            Err(TrainError::Config {
                source_name: source.into(),
                field: field.into(),
                message: message.into(),
            })
        };
        if cfg.threads == 0 {
            return bad("threads", "expected threads >= 1");
        }
        if cfg.diffusion_steps == 0 || cfg.diffusion_steps > 1000 {
            return bad("diffusion_steps", "expected 1 to 1000 diffusion steps");
        }
        if cfg
            .sampling_steps
            .is_some_and(|s| s == 0 || s > cfg.diffusion_steps)
        {
            return bad(
                "sampling_steps",
                "expected 1 to diffusion_steps sampling steps",
            );
        }
        if cfg.demos.per_task == 0 || cfg.demos.attempts == 0 {
            return bad("demos.per_task", "expected per_task and attempts >= 1");
        }
        if !(cfg.demos.action_noise >= 0.0 && cfg.demos.action_noise.is_finite()) {
            return bad("demos.action_noise", "expected a finite σ >= 0");
        }
        if cfg
            .demos
            .start_jitter
            .iter()
            .any(|v| !(v.is_finite() && *v >= 0.0))
        {
            return bad(
                "demos.start_jitter",
                "expected [shift m, angle deg], both finite and >= 0",
            );
        }
        let d = &cfg.denoiser;
        if d.width < 2 || d.heads == 0 || !d.width.is_multiple_of(d.heads) || d.layers == 0 {
            return bad(
                "denoiser.width",
                "expected width >= 2 divisible by heads >= 1, and layers >= 1",
            );
        }
        if d.obs_frames == 0 || d.horizon == 0 || 1 + d.obs_frames + d.horizon > 64 {
            return bad(
                "denoiser.obs_frames",
                "expected obs_frames, horizon >= 1 and 1 + obs_frames + horizon <= 64 tokens",
            );
        }
        let o = &cfg.optim;
        if o.batch == 0 || o.checkpoint_every == 0 {
            return bad("optim.batch", "expected batch and checkpoint_every >= 1");
        }
        if !(o.lr > 0.0 && o.lr.is_finite() && o.weight_decay >= 0.0 && o.weight_decay.is_finite())
        {
            return bad(
                "optim.lr",
                "expected lr > 0 and weight_decay >= 0, both finite",
            );
        }
        if !(0.0..1.0).contains(&o.ema_max_decay) {
            return bad("optim.ema_max_decay", "expected a decay in [0, 1)");
        }
        if cfg.bc.enabled && (cfg.bc.batch == 0 || !(cfg.bc.lr > 0.0 && cfg.bc.lr.is_finite())) {
            return bad("bc.batch", "expected batch >= 1 and a finite lr > 0");
        }
        if let Some((field, message)) = cfg.dagger.problem() {
            return bad(field, message);
        }
        Ok(cfg)
    }

    /// Reads and parses a config file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        Self::from_toml_str(&crate::error::read_text(path)?, &path.display().to_string())
    }
}

/// The rows of a diffusion run's evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiffusionEval {
    /// Demonstrations used (successful teacher episodes).
    pub demos: usize,
    /// The diffusion student (EMA weights, K-step DDPM sampling, first action executed).
    pub diffusion: Vec<SplitResult>,
    /// The BC baseline (empty when disabled).
    pub bc: Vec<SplitResult>,
    /// The DAgger baseline (empty when disabled).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dagger: Vec<SplitResult>,
    /// The exported int8 student sampled by the runtime (`unidex_runtime::diffusion`), same
    /// episodes, its own seeded noise (empty when `eval_runtime` is off).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub diffusion_runtime: Vec<SplitResult>,
    /// The state teacher (mean action), same episodes.
    pub teacher: Vec<SplitResult>,
}

/// Learning rate at optimiser step `step` (0-based): linear warm-up to `lr` over `warmup` steps,
/// then a half cosine to 0 at `total`.
pub fn cosine_lr(step: usize, total: usize, warmup: usize, lr: f32) -> f32 {
    if step < warmup {
        return lr * (step + 1) as f32 / warmup as f32;
    }
    let span = total.saturating_sub(warmup).max(1) as f64;
    let u = ((step - warmup) as f64 / span).min(1.0);
    (lr as f64 * 0.5 * (1.0 + (std::f64::consts::PI * u).cos())) as f32
}

/// Rolls the teacher's mean action out from jittered starts of every training task and keeps up to
/// `per_task` successful episodes per task as MCAP logs in `dir` (written, then removed if the
/// episode failed), then writes `dir/complete`. Returns how many were kept. Deterministic from
/// `seed` (`unidex demos`, and the first stage of `unidex diffusion`).
pub fn collect_demos(
    seed: u64,
    demos: &DemoConfig,
    tcfg: &crate::train::TrainConfig,
    teacher: &crate::ppo::ActorCritic,
    train_set: &crate::tasks::TaskSet,
    dir: &Path,
    progress: &mut dyn Progress,
) -> Result<usize> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let urdf = asset_path(&tcfg.env.hand_urdf);
    let urdf_text = std::fs::read_to_string(&urdf).map_err(io(&urdf))?;
    let model = load_hand(tcfg)?;
    let mut env = GraspEnv::new(tcfg.env.clone(), model);
    let mut ac = teacher.clone();
    let [shift, angle] = demos.start_jitter;
    let sigma = demos.action_noise;
    let mut kept = 0;
    for (i, &task) in train_set.tasks.iter().enumerate() {
        // A geometry-aware teacher acts on its task's z; the recorded observations keep zeros in
        // the geometry slot (as every episode log does), so the student learns without z.
        let z: Option<[f32; GEOMETRY_DIM]> = train_set.features.as_ref().map(|f| {
            f[i * GEOMETRY_DIM..(i + 1) * GEOMETRY_DIM]
                .try_into()
                .expect("GEOMETRY_DIM values")
        });
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xDE30_5EED);
        rng.set_stream(i as u64);
        let mut ok = 0;
        for a in 0..demos.attempts {
            if ok == demos.per_task {
                break;
            }
            let t = task.with_start_jitter(shift, angle.to_radians(), &mut rng);
            let path = dir.join(format!("task-{i:04}-{a:02}.mcap"));
            let object = &train_set.objects[t.object];
            let success = if sigma > 0.0 {
                let mut noise = ChaCha8Rng::seed_from_u64(seed ^ 0x4E01_5E00);
                noise.set_stream((i * demos.attempts + a) as u64);
                let rec = (path.as_path(), urdf_text.as_str(), seed);
                noisy_episode(&mut env, t, object, &mut ac, z, sigma, &mut noise, rec)?
            } else {
                let mut policy = WithGeometry {
                    inner: Box::new(CheckpointPolicy { ac: ac.clone() }),
                    z,
                };
                run_episode(
                    &mut env,
                    t,
                    object,
                    &mut policy,
                    seed,
                    Some((&path, &urdf_text)),
                )?
                .success
            };
            if success || demos.keep_failures {
                ok += 1;
            } else {
                std::fs::remove_file(&path).map_err(io(&path))?;
            }
        }
        kept += ok;
        progress.message(&format!(
            "demos: task {}/{} kept {ok} ({kept} in all)",
            i + 1,
            train_set.tasks.len()
        ));
    }
    write_atomic(&dir.join("complete"), kept.to_string().as_bytes())?;
    Ok(kept)
}

/// One recorded episode of the teacher's mean action plus `N(0, σ²)` noise (clipped), with the clean
/// action as each step's label; `rec` is (log path, hand URDF text, header seed). Returns whether it
/// succeeded at the last step.
#[allow(clippy::too_many_arguments)]
fn noisy_episode(
    env: &mut GraspEnv,
    task: unidex_sim::task::Task,
    object: &unidex_sim::task::TaskObject,
    teacher: &mut crate::ppo::ActorCritic,
    z: Option<[f32; GEOMETRY_DIM]>,
    sigma: f32,
    noise: &mut ChaCha8Rng,
    rec: (&Path, &str, u64),
) -> Result<bool> {
    let (path, urdf_text, seed) = rec;
    let mut obs = env.reset(task, object);
    let policy = format!("teacher mean + N(0, {sigma}^2)");
    let header = header_for(env, seed, object, urdf_text, &policy);
    let mut rec = EpisodeRecorder::create(path, &header, env)?;
    rec.record_initial_observation(env, &obs)?;
    let mut success = false;
    for _ in 0..env.config().episode_length {
        let mut seen = obs;
        if let Some(z) = &z {
            seen[layout::GEOMETRY].copy_from_slice(z);
        }
        let clean = teacher.mean_action(&seen, Par::Seq);
        let exec: Vec<f32> = clean
            .iter()
            .map(|a| (a + sigma * crate::nn::normal(noise) as f32).clamp(-1.0, 1.0))
            .collect();
        rec.record_teacher_action(env, &clean)?;
        let (r, o) = env.step(&exec)?;
        rec.record_step(env, &exec, &r, &o)?;
        obs = o;
        success = r.success;
        if r.done {
            break;
        }
    }
    rec.finish()?;
    Ok(success)
}

/// Every `(episode, step)` window of the demonstrations.
fn windows_of(demos: &[DemoEpisode]) -> Vec<(usize, usize)> {
    demos
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| (0..ep.len()).map(move |t| (e, t)))
        .collect()
}

/// `batch` windows drawn uniformly with replacement.
fn pick(windows: &[(usize, usize)], batch: usize, rng: &mut ChaCha8Rng) -> Vec<(usize, usize)> {
    (0..batch)
        .map(|_| windows[rng.random_range(0..windows.len())])
        .collect()
}

/// A minibatch of windows (normalised observation frames, clean action sequences).
fn gather(
    demos: &[DemoEpisode],
    norm: &ObsNormalizer,
    picks: &[(usize, usize)],
    obs_frames: usize,
    horizon: usize,
) -> (Tensor, Tensor) {
    let b = picks.len();
    let mut obs = Tensor::zeros(b, obs_frames * OBS_DIM);
    let mut act = Tensor::zeros(b, horizon * ACTION_DIM);
    for (r, &(e, t)) in picks.iter().enumerate() {
        let (o, a) = (obs.row_mut(r), act.row_mut(r));
        window(&demos[e], t, obs_frames, horizon, o, a);
        norm.apply(o);
    }
    (obs, act)
}

/// The stream of optimiser step `step`: minibatch draws, then the diffusion steps and noise.
fn step_rng(seed: u64, salt: u64, step: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ salt);
    rng.set_stream(step as u64);
    rng
}

/// The config of an EMA checkpoint: the run's config and the optimiser step it belongs to.
#[derive(Serialize, Deserialize)]
struct EmaTag {
    step: u64,
    config: DiffusionRunConfig,
}

fn ema_step(meta: &crate::nn::CheckpointMeta) -> Option<u64> {
    serde_json::from_str::<EmaTag>(&meta.config)
        .ok()
        .map(|t| t.step)
}

fn train_student(
    cfg: &DiffusionRunConfig,
    out: &Path,
    demos: &[DemoEpisode],
    norm: &ObsNormalizer,
    progress: &mut dyn Progress,
    par: Par,
) -> Result<DiffusionPolicy> {
    let d = &cfg.denoiser;
    let mut init = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut policy = DiffusionPolicy {
        denoiser: Denoiser::new(d, OBS_DIM, ACTION_DIM, &mut init)?,
        schedule: NoiseSchedule::squared_cosine(cfg.diffusion_steps)?,
    };
    let mut adam = Adam {
        weight_decay: cfg.optim.weight_decay,
        ..Adam::new(cfg.optim.lr)
    };
    let mut ema = policy.denoiser.clone();
    let (live_path, ema_path) = (
        out.join("student.safetensors"),
        out.join("student_ema.safetensors"),
    );
    let prev_path = out.join("student_ema.prev.safetensors");
    if live_path.exists() {
        load_checkpoint(&live_path, &mut policy.denoiser, Some(&mut adam))?;
        // The EMA written with the live weights' step: the current file, or the previous one when
        // a kill landed between writing the EMA and the live weights.
        let mut found = false;
        for p in [&ema_path, &prev_path] {
            if p.exists() && ema_step(&load_checkpoint(p, &mut ema, None)?) == Some(adam.steps()) {
                found = true;
                break;
            }
        }
        if !found {
            return Err(TrainError::RunDir {
                path: out.to_path_buf(),
                message: format!(
                    "no EMA checkpoint of step {} beside student.safetensors; remove the student \
                     files to train the student again",
                    adam.steps()
                ),
            });
        }
        progress.message(&format!("resumed the student at step {}", adam.steps()));
    }
    let windows = windows_of(demos);
    let metrics_path = out.join("metrics.jsonl");
    // Lines of the checkpoints up to the resumed step (metrics are written before the weights, so
    // a kill between the two leaves a line of a step that will be trained again).
    let mut metrics: String = if adam.steps() > 0 {
        std::fs::read_to_string(&metrics_path)
            .unwrap_or_default()
            .lines()
            .filter(|l| {
                serde_json::from_str::<serde_json::Value>(l)
                    .ok()
                    .and_then(|v| v["step"].as_u64())
                    .is_some_and(|s| s <= adam.steps())
            })
            .map(|l| format!("{l}\n"))
            .collect()
    } else {
        String::new()
    };
    let total = cfg.optim.steps;
    let (mut window_loss, mut window_steps) = (0.0f64, 0usize);
    for step in adam.steps() as usize..total {
        let mut rng = step_rng(cfg.seed, 0xD1FF_0510, step);
        let picks = pick(&windows, cfg.optim.batch, &mut rng);
        let (obs, act) = gather(demos, norm, &picks, d.obs_frames, d.horizon);
        policy.denoiser.zero_grad();
        let loss = policy.loss_and_backward(&act, &obs, &mut rng, par);
        adam.lr = cosine_lr(step, total, cfg.optim.warmup, cfg.optim.lr);
        adam.step(&mut policy.denoiser);
        ema_update(
            &mut ema,
            &policy.denoiser,
            ema_decay(step as u64, cfg.optim.ema_max_decay),
        );
        window_loss += loss;
        window_steps += 1;
        let done = step + 1;
        let at_checkpoint = done % cfg.optim.checkpoint_every == 0 || done == total;
        if at_checkpoint {
            let mean = window_loss / window_steps as f64;
            let line = serde_json::json!({"step": done, "loss": mean, "lr": adam.lr});
            metrics.push_str(&line.to_string());
            metrics.push('\n');
            (window_loss, window_steps) = (0.0, 0);
            progress.message(&format!("student step {done}/{total} · ε loss {mean:.4}"));
        }
        if at_checkpoint {
            write_atomic(&metrics_path, metrics.as_bytes())?;
            // EMA first (keeping the previous one), then the live weights: a kill anywhere leaves
            // an EMA of the live weights' step.
            if ema_path.exists() {
                std::fs::rename(&ema_path, &prev_path).map_err(io(&ema_path))?;
            }
            let tagged = EmaTag {
                step: done as u64,
                config: cfg.clone(),
            };
            save_checkpoint(&ema_path, &ema, None, &tagged, cfg.threads)?;
            save_checkpoint(&live_path, &policy.denoiser, Some(&adam), cfg, cfg.threads)?;
        }
    }
    if prev_path.exists() {
        std::fs::remove_file(&prev_path).map_err(io(&prev_path))?;
    }
    policy.denoiser = ema;
    Ok(policy)
}

fn train_bc(
    cfg: &DiffusionRunConfig,
    out: &Path,
    demos: &[DemoEpisode],
    norm: &ObsNormalizer,
    progress: &mut dyn Progress,
    par: Par,
) -> Result<Mlp> {
    let mut init = ChaCha8Rng::seed_from_u64(cfg.seed);
    init.set_stream(2);
    let mut bc = Mlp::new(
        OBS_DIM,
        &cfg.bc.hidden,
        ACTION_DIM,
        Init::Orthogonal { gain: 0.01 },
        &mut init,
    );
    let path = out.join("bc.safetensors");
    if path.exists() {
        load_checkpoint(&path, &mut bc, None)?;
        return Ok(bc);
    }
    let mut adam = Adam::new(cfg.bc.lr);
    let windows = windows_of(demos);
    for step in 0..cfg.bc.steps {
        let mut rng = step_rng(cfg.seed, 0x0B0C_0510, step);
        let picks = pick(&windows, cfg.bc.batch, &mut rng);
        let (obs, act) = gather(demos, norm, &picks, 1, 1);
        let loss = mse_step(&mut bc, &mut adam, &obs, &act, par);
        if (step + 1) % 500 == 0 {
            progress.message(&format!(
                "BC step {}/{} · MSE {loss:.4}",
                step + 1,
                cfg.bc.steps,
            ));
        }
    }
    save_checkpoint(&path, &bc, None, cfg, cfg.threads)?;
    Ok(bc)
}

/// Acts for every env from its last `T_o` raw observations (kept per env, reset to `T_o` copies of
/// the first observation at an episode's start), normalised, sampling with `rng`.
struct DiffusionActor<'a> {
    policy: &'a mut DiffusionPolicy,
    norm: &'a ObsNormalizer,
    history: Vec<f32>,
    rng: ChaCha8Rng,
}

impl DiffusionActor<'_> {
    fn act(&mut self, obs: &[f32], started: &[bool], actions: &mut [f32], par: Par) {
        let to = self.policy.denoiser.config.obs_frames;
        let n = started.len();
        self.history.resize(n * to * OBS_DIM, 0.0);
        for e in 0..n {
            let h = &mut self.history[e * to * OBS_DIM..(e + 1) * to * OBS_DIM];
            let o = &obs[e * OBS_DIM..(e + 1) * OBS_DIM];
            if started[e] {
                for f in 0..to {
                    h[f * OBS_DIM..(f + 1) * OBS_DIM].copy_from_slice(o);
                }
            } else {
                h.copy_within(OBS_DIM.., 0);
                h[(to - 1) * OBS_DIM..].copy_from_slice(o);
            }
        }
        let mut x = Tensor::from_vec(n, to * OBS_DIM, self.history.clone());
        self.norm.apply(x.as_mut_slice());
        let seq = self.policy.sample(&x, &mut self.rng, par);
        for e in 0..n {
            actions[e * ACTION_DIM..(e + 1) * ACTION_DIM]
                .copy_from_slice(&seq.row(e)[..ACTION_DIM]);
        }
    }
}

/// Runs `cfg` into `out`: demos from the teacher, the diffusion student and BC trained on them, and
/// the three evaluated on the teacher run's splits. A folder holding part of this run resumes it.
pub fn train_diffusion(
    cfg: &DiffusionRunConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<DiffusionEval> {
    let cfg = cfg.clone();
    with_threads(cfg.threads, move |par| {
        train_inner(&cfg, out, progress, par)
    })?
}

fn train_inner(
    cfg: &DiffusionRunConfig,
    out: &Path,
    progress: &mut dyn Progress,
    par: Par,
) -> Result<DiffusionEval> {
    let mut tdir = RunDir::new(&cfg.teacher).load_teacher()?;
    let tcfg = tdir.cfg.clone();
    let mut teacher = tdir.ac.clone();
    std::fs::create_dir_all(out).map_err(io(out))?;
    let text = toml::to_string(cfg).expect("diffusion config serialises");
    let cfg_path = out.join("config.toml");
    if cfg_path.exists() {
        let old = std::fs::read_to_string(&cfg_path).map_err(io(&cfg_path))?;
        if old != text {
            return Err(TrainError::RunDir {
                path: out.to_path_buf(),
                message:
                    "holds a diffusion run of another config (config.toml differs); use a new --out"
                        .into(),
            });
        }
    }
    write_atomic(&cfg_path, text.as_bytes())?;
    let source = cfg.teacher.display().to_string();
    let train_set = tcfg.tasks.build(Split::Train, &source)?;
    let demo_dir = out.join("demos");
    if !demo_dir.join("complete").exists() {
        let model = load_hand(&tcfg)?;
        let with_z = tdir.with_features(train_set.clone(), model, par)?;
        collect_demos(
            cfg.seed, &cfg.demos, &tcfg, &teacher, &with_z, &demo_dir, progress,
        )?;
    }
    let demos = read_demos(&demo_dir)?;
    if demos.is_empty() {
        return Err(TrainError::RunDir {
            path: demo_dir,
            message: format!(
                "the teacher {source} succeeded in none of its {} demo attempts; nothing to distil",
                cfg.demos.attempts * train_set.tasks.len()
            ),
        });
    }
    let norm = ObsNormalizer::fit(&demos);
    write_atomic(
        &out.join("obs_norm.json"),
        &serde_json::to_vec(&norm).expect("normaliser serialises"),
    )?;
    let mut student = train_student(cfg, out, &demos, &norm, progress, par)?;
    // The student as it samples: all K steps, or S of them (`sampling_steps`).
    if let Some(s) = cfg.sampling_steps {
        student = student.respaced(s)?;
    }
    let mut bc = if cfg.bc.enabled {
        Some(train_bc(cfg, out, &demos, &norm, progress, par)?)
    } else {
        None
    };
    let model = load_hand(&tcfg)?;
    let scaling = crate::export::action_scaling(&tcfg.env, &model).map(|s| s.to_vec());
    let student_blob = super::export::diffusion_blob(&student, &norm, &scaling)?;
    write_atomic(&out.join("student.udxd"), &student_blob)?;
    // Golden vectors: 8 windows' frames spread over the demos.
    let to = cfg.denoiser.obs_frames;
    let all = windows_of(&demos);
    let frames: Vec<Vec<f32>> = all
        .iter()
        .step_by((all.len() / 8).max(1))
        .take(8)
        .map(|&(e, t)| {
            let ep = &demos[e];
            (0..to)
                .flat_map(|f| {
                    let s = (t + f + 1).saturating_sub(to);
                    ep.obs[s * OBS_DIM..(s + 1) * OBS_DIM].to_vec()
                })
                .collect()
        })
        .collect();
    let golden =
        super::export::diffusion_golden(&mut student, &norm, &student_blob, &frames, cfg.seed)?;
    write_atomic(
        &out.join("student.golden.json"),
        &serde_json::to_vec_pretty(&golden).expect("golden vectors serialise"),
    )?;
    // The teacher's config beside it: the env a rollout of the blob runs in.
    write_atomic(&out.join("student.run.toml"), tcfg.to_toml().as_bytes())?;
    let mut dagger = if cfg.dagger.enabled {
        progress.message("training the DAgger baseline");
        let with_z = tdir.with_features(train_set.clone(), model.clone(), par)?;
        Some(train_dagger_baseline(
            &cfg.dagger,
            cfg.seed,
            &out.join("dagger.safetensors"),
            &tcfg,
            &mut teacher,
            &with_z,
            &norm,
            model.clone(),
            cfg,
            cfg.threads,
            progress,
            par,
        )?)
    } else {
        None
    };
    progress.message("evaluating the diffusion student, the baselines and the teacher");
    let n = tcfg.eval_envs();
    let mut eval = DiffusionEval {
        demos: demos.len(),
        diffusion: Vec::new(),
        bc: Vec::new(),
        dagger: Vec::new(),
        diffusion_runtime: Vec::new(),
        teacher: Vec::new(),
    };
    for (si, split) in EVAL_SPLITS.into_iter().enumerate() {
        let set = tcfg.tasks.eval_set(split, &train_set, &source)?;
        let mut r = EnvRunner::new(n.min(set.tasks.len()), &tcfg.env, model.clone());
        let mut actor = DiffusionActor {
            policy: &mut student,
            norm: &norm,
            history: Vec::new(),
            rng: step_rng(cfg.seed, 0xE7A1_0510, si),
        };
        let st = r.evaluate_with(&set, &mut |_, obs, started, actions| {
            actor.act(obs, started, actions, par);
            Ok(())
        })?;
        eval.diffusion.push(SplitResult::of(split, &st));
        if cfg.eval_runtime {
            let blob = unidex_runtime::diffusion::DiffusionBlob::parse(&student_blob)
                .map_err(|e| TrainError::InvalidNetwork(format!("the exported student: {e}")))?;
            let seed = step_rng(cfg.seed, 0xE7A1_0511, si).random::<u64>();
            let mut scratch: Vec<Box<DiffusionScratch>> = (0..n.min(set.tasks.len()))
                .map(|_| Box::default())
                .collect();
            let mut actor = super::runtime_student::RuntimeStudents::new(blob, &mut scratch, seed);
            let st = r.evaluate_with(&set, &mut |_, obs, started, actions| {
                actor.act(obs, started, actions);
                Ok(())
            })?;
            eval.diffusion_runtime.push(SplitResult::of(split, &st));
        }
        if let Some(bc) = bc.as_mut() {
            let st = r.evaluate_with(&set, &mut |_, obs, _, actions| {
                mlp_actions(bc, &norm, obs, actions, par);
                Ok(())
            })?;
            eval.bc.push(SplitResult::of(split, &st));
        }
        if let Some(dagger) = dagger.as_mut() {
            let st = r.evaluate_with(&set, &mut |_, obs, _, actions| {
                mlp_actions(dagger, &norm, obs, actions, par);
                Ok(())
            })?;
            eval.dagger.push(SplitResult::of(split, &st));
        }
        // The students saw no z; a geometry-aware teacher acts on its tasks' z.
        let teacher_set = tdir.with_features(set, model.clone(), par)?;
        let st = r.evaluate(
            &mut MeanAction {
                ac: &mut teacher,
                par,
            },
            &teacher_set,
        )?;
        eval.teacher.push(SplitResult::of(split, &st));
    }
    let json = serde_json::to_vec_pretty(&eval).expect("eval serialises");
    write_atomic(&out.join("eval.json"), &json)?;
    let mut md = format!(
        "Demonstrations: {} successful teacher episodes.\n\n## Diffusion student (EMA, {} DDPM steps{})\n\n{}",
        eval.demos,
        cfg.diffusion_steps,
        cfg.sampling_steps
            .map(|s| format!(", sampled with {s}"))
            .unwrap_or_default(),
        eval_markdown(&eval.diffusion)
    );
    if !eval.bc.is_empty() {
        md.push_str(&format!("\n## BC baseline\n\n{}", eval_markdown(&eval.bc)));
    }
    if !eval.diffusion_runtime.is_empty() {
        md.push_str(&format!(
            "\n## Diffusion student through the runtime (int8 `student.udxd`, its own seeded noise)\n\n{}",
            eval_markdown(&eval.diffusion_runtime)
        ));
    }
    if !eval.dagger.is_empty() {
        md.push_str(&format!(
            "\n## DAgger baseline\n\n{}",
            eval_markdown(&eval.dagger)
        ));
    }
    md.push_str(&format!(
        "\n## State teacher ({})\n\n{}",
        cfg.teacher.display(),
        eval_markdown(&eval.teacher)
    ));
    write_atomic(&out.join("eval.md"), md.as_bytes())?;
    Ok(eval)
}
