//! Optional DAgger warm start of the PPO policy from the privileged scripted grasp.
//!
//! Not in the paper: UniDexGrasp++ trains its state-based teacher by PPO from scratch, with tens of
//! thousands of GPU envs. On a 2-core CPU, PPO from scratch did not find a grasp in 4–5 M env
//! steps (docs/results.md, runs 1–3), so this stage first imitates the scripted top-down grasp
//! (`unidex_sim::scripted`) with DAgger (Ross et al. 2011) and the critic term of eq. 1, then hands
//! the policy to the same PPO loop. Off by default.

use faer::Par;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use std::path::{Path, PathBuf};
use std::time::Instant;

use unidex_sim::observation::{ACTION_DIM, OBS_DIM};

use super::ppo_run::save_ppo_checkpoint_with;
use super::{PpoClock, Progress, RunDir, TrainConfig};
use crate::distill::{distill_epochs, DaggerBuffer, DistillLoss, ScriptedGuide};
use crate::nn::Adam;
use crate::ppo::{ActorCritic, PpoConfig, RolloutBuffer};
use crate::runner::{EnvRunner, EpisodeStats};
use crate::tasks::TaskSet;
use crate::{Result, TrainError};

/// Which teacher the warm start imitates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarmTeacher {
    /// No warm start: PPO from the initial weights (the paper).
    #[default]
    None,
    /// The privileged scripted grasp of `unidex_sim::scripted`.
    Scripted,
}

/// `[warm_start]`: DAgger rounds before PPO. Each round is one whole episode of every env and
/// counts as `episode_length / rollout_steps` of the run's `train.iterations`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WarmStartConfig {
    /// The teacher (`none` turns the stage off). Default `none`.
    pub teacher: WarmTeacher,
    /// DAgger rounds. Default 40.
    pub rounds: usize,
    /// Rounds over which β, the probability that an env executes the teacher's action for an
    /// episode, falls linearly from 1 to 0 (β_r = max(0, 1 − r / beta_rounds)). Default 20.
    pub beta_rounds: usize,
    /// Distance (m) of the wrist from the scripted approach point at which the teacher starts its
    /// descent (`ScriptedGrasp::approach_tolerance`); 0 keeps the clock-driven script, whose phase
    /// the student cannot see. Default 0.01.
    pub approach_tolerance: f32,
    /// The aggregated DAgger dataset keeps the samples of this many most recent rounds (first in,
    /// first out). Default 4.
    pub buffer_rounds: usize,
    /// Passes of minibatch distillation steps over the dataset after each round. Default 4.
    pub epochs: usize,
    /// Samples per distillation minibatch. Default 2048.
    pub minibatch: usize,
    /// Adam learning rate of the distillation. Default 1e-3.
    pub learning_rate: f32,
    /// Weight of the critic term of eq. 1 (value MSE against the student's GAE returns). Default 1.
    pub value_coef: f32,
    /// σ of the Gaussian policy when PPO takes over (log σ is set to its log on every action);
    /// PPO's exploration noise around an imitated grasp must be far below the paper's initial 0.8.
    /// Default 0.2.
    pub ppo_std: f32,
}

impl Default for WarmStartConfig {
    fn default() -> Self {
        WarmStartConfig {
            teacher: WarmTeacher::None,
            rounds: 40,
            beta_rounds: 20,
            approach_tolerance: 0.01,
            buffer_rounds: 4,
            epochs: 4,
            minibatch: 2048,
            learning_rate: 1e-3,
            value_coef: 1.0,
            ppo_std: 0.2,
        }
    }
}

impl WarmStartConfig {
    /// True when the stage runs.
    pub fn enabled(&self) -> bool {
        self.teacher != WarmTeacher::None && self.rounds > 0
    }

    /// β of round `r` (0-based).
    pub fn beta(&self, r: usize) -> f64 {
        if self.beta_rounds == 0 {
            0.0
        } else {
            (1.0 - r as f64 / self.beta_rounds as f64).clamp(0.0, 1.0)
        }
    }
}

/// The checkpoint file of the warm start's aggregated DAgger dataset, inside its checkpoint folder.
pub const WARM_DATA_FILE: &str = "warm_start_dagger.safetensors";

/// What one warm-start round did (for the metrics line and the progress message).
#[derive(Clone, Copy, Debug)]
pub struct RoundReport {
    /// Round index (0-based).
    pub round: usize,
    /// β of the round.
    pub beta: f64,
    /// The student-executed episodes.
    pub stats: EpisodeStats,
    /// The last distillation pass's mean losses.
    pub loss: DistillLoss,
}

impl RoundReport {
    /// The `metrics.jsonl` line (`"phase": "warm_start"`).
    pub fn metrics(
        &self,
        iteration: usize,
        env_steps: u64,
        dt: f64,
        wall_s: f64,
    ) -> serde_json::Value {
        let st = &self.stats;
        serde_json::json!({
            "iteration": iteration,
            "env_steps": env_steps,
            "phase": "warm_start",
            "round": self.round + 1,
            "beta": self.beta,
            "success_rate": (st.episodes > 0).then(|| st.success_rate()),
            "episode_reward": (st.episodes > 0).then(|| st.mean_reward()),
            "action_loss": self.loss.action,
            "value_loss": self.loss.value,
            "steps_per_s": st.env_steps as f64 / dt.max(1e-9),
            "wall_s": wall_s,
        })
    }

    /// One line for the progress display.
    pub fn message(&self, rounds: usize) -> String {
        let st = &self.stats;
        format!(
            "warm start round {}/{rounds}: beta {:.2}, student success {}, action loss {:.4}, value loss {:.3}",
            self.round + 1,
            self.beta,
            if st.episodes > 0 {
                format!("{:.1}% of {}", 100.0 * st.success_rate(), st.episodes)
            } else {
                "-".into()
            },
            self.loss.action,
            self.loss.value
        )
    }
}

/// The warm start's state between rounds: the episode buffer and the aggregated dataset.
pub struct WarmStart {
    buf: RolloutBuffer,
    /// The aggregated DAgger dataset (saved in every warm-start checkpoint).
    pub data: DaggerBuffer,
}

impl WarmStart {
    /// The state for a run at `iteration`: an empty dataset at the start, else the one saved in the
    /// checkpoint folder `latest` (its size must match the config). `None` when the warm start is
    /// off or over.
    pub fn open(
        cfg: &TrainConfig,
        latest: Option<&Path>,
        iteration: usize,
    ) -> Result<Option<Self>> {
        let w = &cfg.warm_start;
        if !w.enabled() || iteration >= w.rounds * cfg.iterations_per_episode() {
            return Ok(None);
        }
        let (envs, len) = (cfg.ppo.num_envs, cfg.env.episode_length);
        let capacity = w.buffer_rounds.max(1) * envs * len;
        let data = match latest {
            Some(dir) if iteration > 0 => {
                let path = dir.join(WARM_DATA_FILE);
                let data = DaggerBuffer::load(&path)?;
                if (data.capacity, data.obs_dim(), data.act_dim())
                    != (capacity, OBS_DIM, ACTION_DIM)
                {
                    return Err(TrainError::CheckpointMismatch {
                        path,
                        what: format!(
                            "the DAgger dataset holds {} samples of {} + {} values, expected {capacity} of {OBS_DIM} + {ACTION_DIM} (warm_start.buffer_rounds × ppo.num_envs × env.episode_length)",
                            data.capacity,
                            data.obs_dim(),
                            data.act_dim()
                        ),
                    });
                }
                data
            }
            _ => DaggerBuffer::new(capacity, OBS_DIM, ACTION_DIM),
        };
        Ok(Some(WarmStart {
            buf: RolloutBuffer::new(len, envs, OBS_DIM, ACTION_DIM),
            data,
        }))
    }
}

/// One DAgger round: a whole episode of every env with the scripted teacher labelling (β of the
/// envs execute it), its samples added to the aggregated dataset, then `cfg.epochs` passes of eq. 1
/// steps over all of it.
#[allow(clippy::too_many_arguments)]
pub fn warm_start_round(
    runner: &mut EnvRunner,
    student: &mut ActorCritic,
    adam: &mut Adam,
    set: &TaskSet,
    state: &mut WarmStart,
    round: usize,
    cfg: &WarmStartConfig,
    ppo: &PpoConfig,
    rng: &mut ChaCha8Rng,
    par: Par,
) -> Result<RoundReport> {
    let mut script = unidex_sim::scripted::ScriptedGrasp::default();
    script.approach_tolerance = cfg.approach_tolerance;
    let mut guide = ScriptedGuide::new(script);
    let beta = cfg.beta(round);
    let WarmStart { buf, data } = state;
    let stats = runner.collect_guided(student, &mut guide, beta, set, buf, rng, ppo.gamma, par)?;
    buf.compute_returns(ppo.gamma, ppo.gae_lambda)?;
    let (od, ad) = (buf.obs_dim, buf.act_dim);
    for i in 0..buf.len() {
        data.push(
            &buf.raw_obs[i * od..(i + 1) * od],
            &buf.actions[i * ad..(i + 1) * ad],
            buf.returns[i],
        );
    }
    let loss = distill_epochs(
        student,
        adam,
        data,
        cfg.epochs,
        cfg.minibatch,
        cfg.value_coef,
        rng,
        par,
    );
    Ok(RoundReport {
        round,
        beta,
        stats,
        loss,
    })
}

/// One warm-start round as a step of a training loop in `run` (a single run or a pipeline stage):
/// [`warm_start_round`] with `cfg.warm_start` (round `clock.iteration / iterations-per-episode`),
/// the clock moved on by one episode, the metrics line appended (and returned) and the progress
/// message sent.
#[allow(clippy::too_many_arguments)]
pub fn warm_start_step(
    run: &RunDir,
    runner: &mut EnvRunner,
    student: &mut ActorCritic,
    adam: &mut Adam,
    set: &TaskSet,
    state: &mut WarmStart,
    cfg: &TrainConfig,
    clock: &mut PpoClock,
    rng: &mut ChaCha8Rng,
    progress: &mut dyn Progress,
    par: Par,
) -> Result<serde_json::Value> {
    let t0 = Instant::now();
    let per_episode = cfg.iterations_per_episode();
    let report = warm_start_round(
        runner,
        student,
        adam,
        set,
        state,
        clock.iteration / per_episode,
        &cfg.warm_start,
        &cfg.ppo,
        rng,
        par,
    )?;
    clock.iteration += per_episode;
    clock.env_steps += report.stats.env_steps as u64;
    let dt = t0.elapsed().as_secs_f64();
    clock.wall_s += dt;
    let line = report.metrics(clock.iteration, clock.env_steps, dt, clock.wall_s);
    run.append_metrics(&line)?;
    progress.message(&report.message(cfg.warm_start.rounds));
    Ok(line)
}

/// A checkpoint inside the warm start: the PPO loop's checkpoint plus the aggregated dataset
/// ([`WARM_DATA_FILE`]).
pub fn save_warm_checkpoint(
    run: &RunDir,
    student: &ActorCritic,
    adam: &Adam,
    rng: &ChaCha8Rng,
    clock: PpoClock,
    cfg: &TrainConfig,
    state: &WarmStart,
) -> Result<PathBuf> {
    save_ppo_checkpoint_with(run, student, adam, rng, clock, cfg, &|dir| {
        state.data.save(&dir.join(WARM_DATA_FILE))
    })
}
