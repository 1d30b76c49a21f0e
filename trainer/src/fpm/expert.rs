//! One UniDexFPM PPO expert (paper sec. IV-A): PPO from scratch on the FPM environment for a set of
//! goals, with the shared PPO core of the grasping trainer ([`ActorCritic`], [`RolloutBuffer`],
//! [`ppo_update`], Adam and its KL-adaptive rate) and the env's mutual or PPO-Sum reward.
//!
//! Each env starts an episode on a goal drawn uniformly from the set and a placement seed of its
//! own (`splitmix(seed ⊕ env ⊕ episode)`), so results do not depend on the thread count. An
//! episode that ends in success or with the object off the table is terminal (no bootstrap); one
//! that reaches the last step is truncated (`γ V(s_T)` is added to its last reward).

use std::path::PathBuf;
use std::sync::Arc;

use faer::Par;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use unidex_sim::arm::ArmModel;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::splitmix64;
use unidex_sim::tasks::fpm::{
    FpmEnv, FpmEnvConfig, FpmPose, FpmRewardConfig, FPM_ACTION_DIM, FPM_OBS_DIM,
};
use unidex_sim::TaskObject;

use crate::nn::Adam;
use crate::ppo::{ppo_update, ActorCritic, PpoConfig, RolloutBuffer, UpdateStats};
use crate::Result;

/// One training task of an expert: an object and a goal grasp of it.
#[derive(Clone)]
pub struct FpmTask {
    /// The object.
    pub object: Arc<TaskObject>,
    /// The goal (object pose in the palm frame, finger joints).
    pub goal: FpmPose,
    /// A name for reports: object, candidate and part of the goal.
    pub name: String,
    /// The goal's cluster, when the expert was trained on clusters.
    pub cluster: Option<usize>,
}

/// A mean-action evaluation: `episodes` episodes of every task (fresh placements each).
#[derive(Clone, Debug, PartialEq)]
pub struct FpmEval {
    /// Successful episodes of each task, in task order.
    pub successes: Vec<usize>,
    /// Episodes of each task.
    pub episodes: usize,
    /// The mean over all episodes of the last step's min factor min(r̃_p, r̃_θ, r̃_j) (eq. 6).
    pub mean_last_min_factor: f64,
}

impl FpmEval {
    /// Successful episodes over all tasks.
    pub fn total_successes(&self) -> usize {
        self.successes.iter().sum()
    }

    /// Episodes over all tasks.
    pub fn total_episodes(&self) -> usize {
        self.successes.len() * self.episodes
    }

    /// The success rate over all tasks (0 when there were none).
    pub fn success_rate(&self) -> f64 {
        self.total_successes() as f64 / self.total_episodes().max(1) as f64
    }
}

/// The metrics of one PPO iteration of an expert (one line of `metrics.jsonl`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FpmIteration {
    /// Iterations completed (1-based).
    pub iteration: usize,
    /// Control steps collected so far.
    pub env_steps: u64,
    /// Episodes that ended in this iteration.
    pub episodes: usize,
    /// Their success rate (`null` if none ended).
    pub success_rate: Option<f64>,
    /// The fraction of them whose object left the table.
    pub off_table_rate: Option<f64>,
    /// Their mean total reward.
    pub episode_reward: Option<f64>,
    /// The mean per-step reward of the rollout.
    pub step_reward: f64,
    /// The mean over the rollout of the smallest normalised goal term, min(r̃_p, r̃_θ, r̃_j) (the
    /// mutual reward's scale, eq. 6; logged for PPO-Sum too, where it does not enter the reward).
    pub step_min_factor: f64,
    /// The mean over the rollout of the goal errors φ_p (m), φ_θ (rad), φ_j (rad) (eqs. 2-4):
    /// which of the three keeps the min factor low.
    #[serde(default)]
    pub step_errors: [f64; 3],
    /// The PPO update.
    #[serde(flatten)]
    pub update: UpdateStats,
}

/// Where every env of a runner stands between iterations (a checkpoint's `runner.json`): its task,
/// control steps and executed actions since its reset, episodes started, and reward so far. The
/// sim is deterministic, so resetting to the episode's seed and replaying the actions restores
/// each world exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FpmRunnerState {
    /// Task index of each env.
    pub task: Vec<usize>,
    /// Control steps since each env's reset (0: reset at the next step).
    pub steps: Vec<usize>,
    /// Episodes each env has ended.
    pub episodes: Vec<u64>,
    /// Reward of each env's current episode so far.
    pub reward: Vec<f64>,
    /// The clipped actions each env executed since its reset, `steps[e] × 26` values.
    pub actions: Vec<Vec<f32>>,
}

/// N FPM envs with their episode state, stepped in parallel.
pub struct FpmRunner {
    envs: Vec<FpmEnv>,
    obs: Vec<f32>,
    task: Vec<usize>,
    steps: Vec<usize>,
    episodes: Vec<u64>,
    reward: Vec<f64>,
    actions: Vec<Vec<f32>>,
    seed: u64,
}

impl FpmRunner {
    /// A runner over `envs`; `seed` feeds every episode's placement seed.
    pub fn new(envs: Vec<FpmEnv>, seed: u64) -> Self {
        let n = envs.len();
        FpmRunner {
            envs,
            obs: vec![0.0; n * FPM_OBS_DIM],
            task: vec![0; n],
            steps: vec![0; n],
            episodes: vec![0; n],
            reward: vec![0.0; n],
            actions: vec![Vec::new(); n],
            seed,
        }
    }

    /// A runner over `n` fresh envs of `cfg` on the rig `hand` + `arm`.
    pub fn build(
        cfg: &FpmEnvConfig,
        hand: &Arc<HandModel>,
        arm: &Arc<ArmModel>,
        n: usize,
        seed: u64,
    ) -> Result<Self> {
        let envs = (0..n)
            .map(|_| FpmEnv::new(cfg.clone(), hand.clone(), arm.clone()))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        Ok(Self::new(envs, seed))
    }

    /// Sets every env's reward settings (see [`FpmEnv::set_reward`]).
    pub fn set_reward(&mut self, reward: FpmRewardConfig) {
        for env in &mut self.envs {
            env.set_reward(reward);
        }
    }

    /// The state a checkpoint keeps.
    pub fn state(&self) -> FpmRunnerState {
        FpmRunnerState {
            task: self.task.clone(),
            steps: self.steps.clone(),
            episodes: self.episodes.clone(),
            reward: self.reward.clone(),
            actions: self.actions.clone(),
        }
    }

    /// Restores `state` (saved by [`Self::state`] of a runner with as many envs): every env in
    /// an episode is reset to it and its actions replayed.
    pub fn restore(&mut self, state: FpmRunnerState, tasks: &[FpmTask]) -> Result<()> {
        let n = self.len();
        let ok = [
            state.task.len(),
            state.steps.len(),
            state.episodes.len(),
            state.reward.len(),
        ]
        .iter()
        .all(|&l| l == n)
            && state.actions.len() == n
            && state
                .actions
                .iter()
                .zip(&state.steps)
                .all(|(a, &s)| a.len() == s * FPM_ACTION_DIM)
            && state.task.iter().all(|&t| t < tasks.len());
        if !ok {
            return Err(crate::TrainError::InvalidNetwork(format!(
                "runner state does not fit {n} envs and {} tasks",
                tasks.len()
            )));
        }
        self.task = state.task;
        self.steps = state.steps;
        self.episodes = state.episodes;
        self.reward = state.reward;
        self.actions = state.actions;
        let seeds: Vec<u64> = (0..n).map(|e| self.episode_seed(e)).collect();
        let (task, steps, actions) = (&self.task, &self.steps, &self.actions);
        self.envs
            .par_iter_mut()
            .zip(self.obs.par_chunks_mut(FPM_OBS_DIM))
            .enumerate()
            .filter(|(e, _)| steps[*e] > 0)
            .try_for_each(|(e, (env, o))| -> Result<()> {
                let t = &tasks[task[e]];
                o.copy_from_slice(&env.reset(&t.object, t.goal, seeds[e]));
                for a in actions[e].chunks_exact(FPM_ACTION_DIM) {
                    let (_, ob) = env.step(a)?;
                    o.copy_from_slice(&ob);
                }
                Ok(())
            })
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// True without envs.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    fn episode_seed(&self, e: usize) -> u64 {
        splitmix64(self.seed ^ ((e as u64) << 40) ^ self.episodes[e])
    }

    /// Resets every env with `steps == 0` to a task drawn from `rng` (envs in order).
    fn reset_new(&mut self, tasks: &[FpmTask], rng: &mut ChaCha8Rng) {
        let fresh: Vec<bool> = self.steps.iter().map(|&s| s == 0).collect();
        for e in (0..self.len()).filter(|&e| fresh[e]) {
            self.task[e] = rng.random_range(0..tasks.len());
            self.reward[e] = 0.0;
            self.actions[e].clear();
        }
        let seeds: Vec<u64> = (0..self.len()).map(|e| self.episode_seed(e)).collect();
        let task = &self.task;
        self.envs
            .par_iter_mut()
            .zip(self.obs.par_chunks_mut(FPM_OBS_DIM))
            .enumerate()
            .filter(|(e, _)| fresh[*e])
            .for_each(|(e, (env, o))| {
                let t = &tasks[task[e]];
                o.copy_from_slice(&env.reset(&t.object, t.goal, seeds[e]));
            });
    }

    /// Collects `buf.steps` steps of every env with actions sampled from `ac`; returns the ended
    /// episodes' (count, successes, off-table, summed reward), the rollout's summed step reward
    /// and minimum factor, and its summed goal errors φ_p (m), φ_θ (rad), φ_j (rad).
    pub fn collect(
        &mut self,
        ac: &mut ActorCritic,
        tasks: &[FpmTask],
        buf: &mut RolloutBuffer,
        rng: &mut ChaCha8Rng,
        cfg: &PpoConfig,
        par: Par,
    ) -> Result<[f64; 9]> {
        let n = self.len();
        let mut out = [0.0f64; 9];
        buf.clear();
        buf.log_std = ac.log_std.value.as_slice().to_vec();
        let mut actions = vec![0.0f32; n * FPM_ACTION_DIM];
        for _ in 0..buf.steps {
            self.reset_new(tasks, rng);
            if cfg.normalize_observations {
                ac.norm.update(&self.obs);
            }
            buf.raw_obs.extend_from_slice(&self.obs);
            buf.task_ids.extend_from_slice(&self.task);
            let x = ac.normalized(&self.obs);
            let mu = ac.mean(&x, par);
            let v = ac.value(&x, par);
            let (a, lp) = ac.sample(&mu, rng);
            for (o, s) in actions.iter_mut().zip(a.as_slice()) {
                *o = s.clamp(-cfg.clip_actions, cfg.clip_actions);
            }
            let results: Vec<_> = self
                .envs
                .par_iter_mut()
                .zip(actions.par_chunks(FPM_ACTION_DIM))
                .zip(self.obs.par_chunks_mut(FPM_OBS_DIM))
                .map(|((env, a), o)| {
                    let (r, ob) = env.step(a)?;
                    o.copy_from_slice(&ob);
                    Ok(r)
                })
                .collect::<std::result::Result<_, unidex_sim::SimError>>()?;
            let mut rewards: Vec<f32> = results.iter().map(|r| r.reward.total).collect();
            let dones: Vec<bool> = results.iter().map(|r| r.done).collect();
            let truncated: Vec<bool> = results
                .iter()
                .map(|r| r.done && !r.success && !r.off_table)
                .collect();
            if truncated.iter().any(|&t| t) {
                let v_final = ac.value(&ac.normalized(&self.obs), par);
                for e in (0..n).filter(|&e| truncated[e]) {
                    rewards[e] += cfg.gamma * v_final[e];
                }
            }
            for (e, r) in results.iter().enumerate() {
                self.actions[e]
                    .extend_from_slice(&actions[e * FPM_ACTION_DIM..(e + 1) * FPM_ACTION_DIM]);
                self.reward[e] += f64::from(r.reward.total);
                out[4] += f64::from(r.reward.total);
                out[5] += f64::from(
                    r.reward
                        .normalized
                        .iter()
                        .copied()
                        .fold(f32::INFINITY, f32::min),
                );
                let err = &r.reward.errors;
                out[6] += f64::from(err.position);
                out[7] += f64::from(err.rotation);
                out[8] += f64::from(err.joints);
                self.steps[e] += 1;
                if r.done {
                    out[0] += 1.0;
                    out[1] += f64::from(u8::from(r.success));
                    out[2] += f64::from(u8::from(r.off_table));
                    out[3] += self.reward[e];
                    self.steps[e] = 0;
                    self.episodes[e] += 1;
                    self.actions[e].clear();
                }
            }
            buf.obs.extend_from_slice(x.as_slice());
            buf.actions.extend_from_slice(a.as_slice());
            buf.mean.extend_from_slice(mu.as_slice());
            buf.log_prob.extend_from_slice(&lp);
            buf.values.extend_from_slice(&v);
            buf.rewards.extend_from_slice(&rewards);
            buf.dones.extend_from_slice(&dones);
        }
        let mut last = ac.value(&ac.normalized(&self.obs), par);
        for (v, &s) in last.iter_mut().zip(&self.steps) {
            if s == 0 {
                *v = 0.0;
            }
        }
        buf.last_values = last;
        Ok(out)
    }

    /// The mean-action success of `ac` over `episodes` episodes of every task (placement seeds
    /// `eval_seed`, `eval_seed + 1`, …), envs in parallel.
    pub fn evaluate(
        &mut self,
        ac: &mut ActorCritic,
        tasks: &[FpmTask],
        episodes: usize,
        eval_seed: u64,
        par: Par,
    ) -> Result<FpmEval> {
        let jobs: Vec<(usize, u64)> = (0..tasks.len())
            .flat_map(|t| (0..episodes).map(move |k| (t, eval_seed + k as u64)))
            .collect();
        let mut successes = vec![0usize; tasks.len()];
        let mut factor = 0.0f64;
        let n = self.len();
        for chunk in jobs.chunks(n) {
            let m = chunk.len();
            let mut obs = vec![0.0f32; m * FPM_OBS_DIM];
            self.envs[..m]
                .par_iter_mut()
                .zip(obs.par_chunks_mut(FPM_OBS_DIM))
                .zip(chunk.par_iter())
                .for_each(|((env, o), &(t, s))| {
                    o.copy_from_slice(&env.reset(&tasks[t].object, tasks[t].goal, s));
                });
            let mut live = vec![true; m];
            let mut last_factor = vec![0.0f32; m];
            while live.iter().any(|&l| l) {
                let a = ac.mean(&ac.normalized(&obs), par);
                let res: Vec<_> = self.envs[..m]
                    .par_iter_mut()
                    .zip(obs.par_chunks_mut(FPM_OBS_DIM))
                    .zip(a.as_slice().par_chunks(FPM_ACTION_DIM))
                    .zip(live.par_iter())
                    .map(|(((env, o), a), &l)| {
                        if !l {
                            return Ok(None);
                        }
                        let (r, ob) = env.step(a)?;
                        o.copy_from_slice(&ob);
                        Ok(Some(r))
                    })
                    .collect::<std::result::Result<_, unidex_sim::SimError>>()?;
                for (e, r) in res.iter().enumerate() {
                    if let Some(r) = r {
                        last_factor[e] = r
                            .reward
                            .normalized
                            .iter()
                            .copied()
                            .fold(f32::INFINITY, f32::min);
                        if r.done {
                            live[e] = false;
                            successes[chunk[e].0] += usize::from(r.success);
                        }
                    }
                }
            }
            factor += last_factor.iter().map(|&f| f64::from(f)).sum::<f64>();
        }
        Ok(FpmEval {
            successes,
            episodes,
            mean_last_min_factor: factor / jobs.len().max(1) as f64,
        })
    }
}

/// One PPO iteration of an expert: collect, update, metrics.
#[allow(clippy::too_many_arguments)]
pub fn fpm_iteration(
    runner: &mut FpmRunner,
    ac: &mut ActorCritic,
    adam: &mut Adam,
    buf: &mut RolloutBuffer,
    tasks: &[FpmTask],
    rng: &mut ChaCha8Rng,
    cfg: &PpoConfig,
    iteration: usize,
    env_steps: &mut u64,
    par: Par,
) -> Result<FpmIteration> {
    let [ended, ok, off, reward, step_reward, factor, e_p, e_r, e_j] =
        runner.collect(ac, tasks, buf, rng, cfg, par)?;
    let samples = (buf.steps * runner.len()) as f64;
    *env_steps += samples as u64;
    let update = ppo_update(ac, adam, buf, cfg, rng, par)?;
    let per = |x: f64| (ended > 0.0).then(|| x / ended);
    Ok(FpmIteration {
        iteration,
        env_steps: *env_steps,
        episodes: ended as usize,
        success_rate: per(ok),
        off_table_rate: per(off),
        episode_reward: per(reward),
        step_reward: step_reward / samples,
        step_min_factor: factor / samples,
        step_errors: [e_p / samples, e_r / samples, e_j / samples],
        update,
    })
}

/// Where an expert's run folder keeps what.
pub fn metrics_path(out: &std::path::Path) -> PathBuf {
    out.join("metrics.jsonl")
}
