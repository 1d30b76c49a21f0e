//! Runs policies in a batch of grasping envs: PPO rollouts and evaluation episodes.
//!
//! By default the episodes of all envs run in lockstep (every env resets together, with tasks drawn
//! from the run's RNG). With `desync_episodes` each env's first episode is cut to a random length,
//! after which every env resets on its own when its episode ends. Either way the runner's own state
//! between two steps is small: each env's task, episode length, step and the actions it executed
//! since its reset ([`RunnerState`]). The simulator is deterministic, so replaying those actions
//! rebuilds every env bit for bit: that is what a checkpoint stores, and a resumed run continues
//! bit-identically wherever it was stopped.

use std::sync::Arc;
use std::time::Instant;

use faer::Par;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use unidex_sim::hand::HandModel;
use unidex_sim::observation::{layout, ACTION_DIM, GEOMETRY_DIM, OBS_DIM};
use unidex_sim::{EnvConfig, StepResult, Task, VecEnv};

use crate::nn::Tensor;
use crate::ppo::{ActorCritic, PpoConfig, RolloutBuffer, ROOT_CHANNELS};
use crate::tasks::TaskSet;
use crate::Result;

/// Maps a batch of raw observations (`[n, OBS_DIM]`) to actions (`[n, ACTION_DIM]`, in `[-1, 1]`).
pub trait BatchPolicy {
    /// Writes the actions for `obs` into `actions`.
    fn act(&mut self, obs: &[f32], actions: &mut [f32]) -> Result<()>;
}

/// The actions of one [`EnvRunner::step_with`] step: `(envs, raw observations, which envs just
/// started an episode, actions out)`.
pub type StepActions<'a> = dyn FnMut(&VecEnv, &[f32], &[bool], &mut [f32]) -> Result<()> + 'a;

/// The network input of a learner that does not read the normalised observation: from the envs
/// and their raw observations (`[n, OBS_DIM]`), the `[n, ac.obs_dim()]` tensor the actor-critic
/// reads (e.g. the frozen vision backbone's `[feature, R̂_t]` from the rendered clouds).
pub type Features<'a> = dyn FnMut(&VecEnv, &[f32]) -> Result<Tensor> + 'a;

/// The deterministic policy of an actor-critic: its clipped mean action.
pub struct MeanAction<'a> {
    /// The actor-critic.
    pub ac: &'a mut ActorCritic,
    /// Thread policy for the forward pass.
    pub par: Par,
}

impl BatchPolicy for MeanAction<'_> {
    fn act(&mut self, obs: &[f32], actions: &mut [f32]) -> Result<()> {
        actions.copy_from_slice(&self.ac.mean_action(obs, self.par));
        Ok(())
    }
}

/// A teacher that labels states with the whole env in view (e.g. the privileged scripted grasp,
/// which reads the object's extents from the physics world at reset and the episode step).
pub trait Guide {
    /// Called after every env of `envs` was reset to a new episode.
    fn reset(&mut self, envs: &VecEnv);
    /// Writes the teacher action for every env (`[n, ACTION_DIM]`, in `[-1, 1]`) for the raw
    /// observations `obs` at episode step `t` (0-based).
    fn label(&mut self, envs: &VecEnv, obs: &[f32], t: usize, actions: &mut [f32]);
}

/// How one evaluated episode ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TaskOutcome {
    /// The object was at the lift target at the last step (sec. 5.1).
    pub success: bool,
    /// The object was at the lift target at some step (the released code's sticky success).
    pub sticky: bool,
}

/// Counts from a rollout or an evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeStats {
    /// Episodes that ended.
    pub episodes: usize,
    /// Of those, episodes whose object was at the lift target at the last step (sec. 5.1).
    pub successes: usize,
    /// Of those, episodes whose object was at the lift target at some step (the released
    /// code's sticky success; at least `successes`).
    pub sticky_successes: usize,
    /// Sum of the episodes' total rewards.
    pub reward_sum: f64,
    /// Control steps taken (summed over envs).
    pub env_steps: usize,
    /// Wall-clock seconds spent stepping and resetting the envs (informational; never feeds a
    /// result).
    pub sim_s: f64,
    /// Wall-clock seconds spent in the policy: normalising, forward passes and sampling
    /// (informational).
    pub policy_s: f64,
}

impl EpisodeStats {
    /// `successes / episodes` (0 when none ended).
    pub fn success_rate(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            self.successes as f64 / self.episodes as f64
        }
    }

    /// `sticky_successes / episodes` (0 when none ended).
    pub fn sticky_success_rate(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            self.sticky_successes as f64 / self.episodes as f64
        }
    }

    /// Mean episode reward (0 when none ended).
    pub fn mean_reward(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            self.reward_sum / self.episodes as f64
        }
    }
}

/// Where a runner's envs stand between two steps: enough to rebuild them exactly
/// ([`EnvRunner::restore`]) by replaying each env's actions since its reset.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunnerState {
    /// Whether the runner has started its first episodes (the desynchronised first lengths are
    /// drawn once, then).
    pub started: bool,
    /// Task index of each env.
    pub task_ids: Vec<usize>,
    /// Length of each env's current episode (control steps).
    pub lengths: Vec<usize>,
    /// Control steps each env has taken in its current episode (0: it resets before its next step).
    pub steps: Vec<usize>,
    /// The clipped actions each env executed since its reset, `steps[e] × ACTION_DIM` values each.
    pub actions: Vec<Vec<f32>>,
    /// The exploration noise `ε` of each env's last step (`[n, ACTION_DIM]` row-major) with
    /// `PpoConfig::noise_correlation` or `root_noise_correlation`; empty otherwise.
    pub noise: Vec<f32>,
    /// The lift height (m) of each env's current episode with the lift-target curriculum
    /// (`PpoConfig::lift_height_start`); empty otherwise (every episode the env's own height).
    pub lift_heights: Vec<f32>,
    /// The hand's start offset of each env's current episode (`Task::start_offset`: m and rad) with
    /// the training start jitter (`PpoConfig::start_jitter`); empty otherwise (every episode from
    /// its task's own start).
    pub start_offsets: Vec<[f32; 6]>,
}

impl RunnerState {
    /// True when every env is between episodes.
    pub fn at_episode_boundary(&self) -> bool {
        self.steps.iter().all(|&s| s == 0)
    }
}

/// `N` grasping envs run as one batch.
pub struct EnvRunner {
    envs: VecEnv,
    obs: Vec<f32>,
    results: Vec<StepResult>,
    episode_reward: Vec<f64>,
    state: RunnerState,
    episode_length: usize,
    /// The env config's lift height (m): evaluation's, and training's without a curriculum.
    base_lift_height: f32,
    /// The lift height of the episodes the next rollout starts (the curriculum's `h(s)`).
    next_lift_height: Option<f32>,
}

impl EnvRunner {
    /// `n` envs of `cfg` with the shared hand `model`.
    pub fn new(n: usize, cfg: &EnvConfig, model: Arc<HandModel>) -> Self {
        EnvRunner {
            envs: VecEnv::new(n, cfg, model),
            obs: vec![0.0; n * OBS_DIM],
            results: Vec::with_capacity(n),
            episode_reward: vec![0.0; n],
            state: RunnerState {
                started: false,
                task_ids: vec![0; n],
                lengths: vec![cfg.episode_length; n],
                steps: vec![0; n],
                actions: vec![Vec::new(); n],
                noise: Vec::new(),
                lift_heights: Vec::new(),
                start_offsets: Vec::new(),
            },
            episode_length: cfg.episode_length,
            base_lift_height: cfg.lift_height,
            next_lift_height: None,
        }
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// True when there are no envs.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// True when every env is between episodes (the next step resets all of them).
    pub fn at_episode_boundary(&self) -> bool {
        self.state.at_episode_boundary()
    }

    /// Every env's current raw observation, `[n, OBS_DIM]` (after a step that ended an episode, its
    /// final state: the reset comes with the next step).
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// Every env's reward of the last step (`[n]`, empty before the first step).
    pub fn last_rewards(&self) -> Vec<f32> {
        self.results.iter().map(|r| r.reward.total).collect()
    }

    /// The envs.
    pub fn envs(&self) -> &VecEnv {
        &self.envs
    }

    /// Index (into the task set's tasks) of the task each env is running.
    pub fn task_ids(&self) -> &[usize] {
        &self.state.task_ids
    }

    /// Sets the lift height (m) of the episodes that the next rollouts start, `None` for the env
    /// config's own (the lift-target curriculum sets it before every iteration).
    pub fn set_lift_height(&mut self, h: Option<f32>) {
        self.next_lift_height = h;
    }

    /// The curriculum's lift height after `env_steps` env steps (`cfg.lift_height_at` with this
    /// runner's env height), `None` without the curriculum.
    pub fn lift_height_at(&self, cfg: &PpoConfig, env_steps: u64) -> Option<f32> {
        cfg.lift_height_at(env_steps, self.base_lift_height)
    }

    /// The runner's state, for a checkpoint.
    pub fn state(&self) -> &RunnerState {
        &self.state
    }

    /// Rebuilds the envs at `state` on the tasks of `set` (as saved by [`EnvRunner::state`] from a
    /// runner of the same size and config): every env in mid-episode is reset to its task and
    /// replays its actions, so its physics, observation, episode reward and sticky success are
    /// bit-identical to the saved runner's.
    pub fn restore(&mut self, state: RunnerState, set: &TaskSet) -> Result<()> {
        let n = self.len();
        let ok = state.task_ids.len() == n
            && state.lengths.len() == n
            && state.steps.len() == n
            && state.actions.len() == n
            && (0..n).all(|e| {
                state.task_ids[e] < set.tasks.len()
                    && state.steps[e] <= state.lengths[e]
                    && state.lengths[e] <= self.episode_length
                    && state.actions[e].len() == state.steps[e] * ACTION_DIM
            })
            && (state.noise.is_empty() || state.noise.len() == n * ACTION_DIM)
            && (state.lift_heights.is_empty()
                || (state.lift_heights.len() == n
                    && state.lift_heights.iter().all(|h| *h > 0.0 && h.is_finite())))
            && (state.start_offsets.is_empty()
                || (state.start_offsets.len() == n
                    && state.start_offsets.iter().flatten().all(|v| v.is_finite())));
        if !ok {
            return Err(crate::TrainError::Shape {
                what: "runner state",
                message: format!(
                    "expected {n} envs with task ids below {}, steps <= lengths <= {}, \
                     steps × {ACTION_DIM} actions each, no noise or {ACTION_DIM} values per env, \
                     no lift heights or a positive one per env and no start offsets or six finite \
                     values per env",
                    set.tasks.len(),
                    self.episode_length
                ),
            });
        }
        let mask: Vec<bool> = state.steps.iter().map(|&s| s > 0).collect();
        self.state.task_ids.copy_from_slice(&state.task_ids);
        self.state.lift_heights.clone_from(&state.lift_heights);
        self.state.start_offsets.clone_from(&state.start_offsets);
        self.reset_masked(&mask, set)?;
        let replayed: Vec<Result<f64>> = self
            .envs
            .envs_mut()
            .par_iter_mut()
            .zip(state.actions.par_iter())
            .zip(self.obs.par_chunks_mut(OBS_DIM))
            .map(|((env, actions), o)| {
                let mut reward = 0.0f64;
                for a in actions.chunks(ACTION_DIM) {
                    let (r, ob) = env.step(a)?;
                    reward += r.reward.total as f64;
                    o.copy_from_slice(&ob);
                }
                Ok(reward)
            })
            .collect();
        for (e, r) in replayed.into_iter().enumerate() {
            if mask[e] {
                self.episode_reward[e] = r?;
            }
        }
        self.state = state;
        Ok(())
    }

    /// Advances every env's exploration noise by one step: `ε ← ρ ε + √(1 − ρ²) ξ` with
    /// `ρ = finger_rho` on the finger channels and `ρ = root_rho` on the six root channels (white,
    /// `ε ← ξ`, where that ρ is 0), `ξ ~ N(0, 1)` drawn from `rng` env by env; an env at its episode's
    /// first step takes `ε = ξ` everywhere.
    fn correlate_noise(&mut self, finger_rho: f32, root_rho: f32, rng: &mut ChaCha8Rng) {
        let n = self.len();
        self.state.noise.resize(n * ACTION_DIM, 0.0);
        let keep = |rho: f32| (1.0 - rho * rho).sqrt();
        let (keep_finger, keep_root) = (keep(finger_rho), keep(root_rho));
        for (e, eps) in self.state.noise.chunks_exact_mut(ACTION_DIM).enumerate() {
            let fresh = self.state.steps[e] == 0;
            for (j, v) in eps.iter_mut().enumerate() {
                let xi = crate::nn::normal(rng) as f32;
                let (rho, keep) = if j < ROOT_CHANNELS {
                    (root_rho, keep_root)
                } else {
                    (finger_rho, keep_finger)
                };
                *v = if fresh || rho == 0.0 {
                    xi
                } else {
                    rho * *v + keep * xi
                };
            }
        }
    }

    /// Resets env `i` to task `ids[i]` of `set`, with its geometry feature when the set has them.
    /// Resets every env to its task of `ids`, from the task's own start (no training jitter).
    fn reset(&mut self, ids: &[usize], set: &TaskSet) -> Result<()> {
        self.state.task_ids.copy_from_slice(ids);
        self.state.start_offsets.clear();
        self.reset_masked(&vec![true; ids.len()], set)
    }

    /// Resets every env `e` with `mask[e]` to its task `self.state.task_ids[e]` of `set` (with its
    /// geometry feature when the set has them, the lift height `self.state.lift_heights[e]`, or
    /// the env config's without a curriculum, and the start offset `self.state.start_offsets[e]`
    /// in place of the task's own with the training start jitter) and zeroes its episode reward.
    fn reset_masked(&mut self, mask: &[bool], set: &TaskSet) -> Result<()> {
        let tasks: Vec<Task> = self
            .state
            .task_ids
            .iter()
            .enumerate()
            .map(|(e, &i)| match self.state.start_offsets.get(e) {
                Some(&start_offset) => Task {
                    start_offset,
                    ..set.tasks[i]
                },
                None => set.tasks[i],
            })
            .collect();
        for e in (0..mask.len()).filter(|&e| mask[e]) {
            let h = self
                .state
                .lift_heights
                .get(e)
                .copied()
                .unwrap_or(self.base_lift_height);
            self.envs.env_mut(e).set_lift_height(h);
        }
        self.envs
            .reset_where(mask, &tasks, &set.objects, &mut self.obs)?;
        for (e, &t) in self.state.task_ids.iter().enumerate() {
            if !mask[e] {
                continue;
            }
            if let Some(f) = &set.features {
                let z: [f32; GEOMETRY_DIM] = f[t * GEOMETRY_DIM..(t + 1) * GEOMETRY_DIM]
                    .try_into()
                    .expect("GEOMETRY_DIM values");
                self.envs.env_mut(e).set_geometry_feature(&z);
                self.obs[e * OBS_DIM + layout::GEOMETRY.start..e * OBS_DIM + layout::GEOMETRY.end]
                    .copy_from_slice(&z);
            }
            self.episode_reward[e] = 0.0;
            self.state.actions[e].clear();
        }
        Ok(())
    }

    /// What `ac` reads of the current states: `features` of them, or the normalised observation.
    fn input(&self, ac: &ActorCritic, features: &mut Option<&mut Features<'_>>) -> Result<Tensor> {
        match features {
            Some(f) => {
                let x = f(&self.envs, &self.obs)?;
                if x.rows() != self.len() || x.cols() != ac.obs_dim() {
                    return Err(crate::TrainError::Shape {
                        what: "features",
                        message: format!(
                            "expected [{}, {}], got [{}, {}]",
                            self.len(),
                            ac.obs_dim(),
                            x.rows(),
                            x.cols()
                        ),
                    });
                }
                Ok(x)
            }
            None => Ok(ac.normalized(&self.obs)),
        }
    }

    /// Collects `buf.steps` steps of every env with actions sampled from `ac` (PPO's rollout phase).
    ///
    /// An env between episodes first resets to a task drawn uniformly from `set` with `rng` (envs in
    /// order), then, with `cfg.start_jitter`, draws its start offset from `rng` (envs in order). On the runner's very first reset with `cfg.desync_episodes`, each env's first episode
    /// is cut to `episode_length − k` steps with `k` uniform in `[0, episode_length)`. With
    /// `cfg.normalize_observations` the normaliser is updated with each step's raw observations
    /// before they are normalised. A time-limit end adds `γ V(s_final)` to the last reward (the
    /// episode is truncated, not terminated).
    pub fn collect(
        &mut self,
        ac: &mut ActorCritic,
        set: &TaskSet,
        buf: &mut RolloutBuffer,
        rng: &mut ChaCha8Rng,
        cfg: &PpoConfig,
        par: Par,
    ) -> Result<EpisodeStats> {
        self.collect_with(ac, set, buf, rng, cfg, par, None)
    }

    /// [`EnvRunner::collect`] with the actor-critic reading `features` of every state in place of
    /// its normalised observation (its normaliser then neither updated nor used); `buf.obs` holds
    /// those inputs, so the PPO update trains on them. `None` is [`EnvRunner::collect`].
    #[allow(clippy::too_many_arguments)]
    pub fn collect_with(
        &mut self,
        ac: &mut ActorCritic,
        set: &TaskSet,
        buf: &mut RolloutBuffer,
        rng: &mut ChaCha8Rng,
        cfg: &PpoConfig,
        par: Par,
        mut features: Option<&mut Features<'_>>,
    ) -> Result<EpisodeStats> {
        let n = self.len();
        let mut stats = EpisodeStats::default();
        buf.clear();
        buf.log_std = ac.log_std.value.as_slice().to_vec();
        let mut actions = vec![0.0f32; n * ACTION_DIM];
        let mut dones = vec![false; n];
        for _ in 0..buf.steps {
            let mask: Vec<bool> = self.state.steps.iter().map(|&s| s == 0).collect();
            let t_reset = Instant::now();
            if mask.iter().any(|&m| m) {
                for e in (0..n).filter(|&e| mask[e]) {
                    self.state.task_ids[e] = rng.random_range(0..set.tasks.len());
                    self.state.lengths[e] = self.episode_length;
                }
                if let Some(h) = self.next_lift_height {
                    self.state.lift_heights.resize(n, h);
                    for e in (0..n).filter(|&e| mask[e]) {
                        self.state.lift_heights[e] = h;
                    }
                }
                if let Some([shift, degrees]) = cfg.start_jitter {
                    self.state.start_offsets.resize(n, [0.0; 6]);
                    for e in (0..n).filter(|&e| mask[e]) {
                        let task = set.tasks[self.state.task_ids[e]];
                        self.state.start_offsets[e] = task
                            .with_start_jitter(shift, degrees.to_radians(), rng)
                            .start_offset;
                    }
                }
                if !self.state.started && cfg.desync_episodes {
                    for len in self.state.lengths.iter_mut() {
                        *len = self.episode_length - rng.random_range(0..self.episode_length);
                    }
                }
                self.state.started = true;
                self.reset_masked(&mask, set)?;
            }
            stats.sim_s += t_reset.elapsed().as_secs_f64();
            let t_policy = Instant::now();
            if cfg.normalize_observations && features.is_none() {
                ac.norm.update(&self.obs);
            }
            buf.raw_obs.extend_from_slice(&self.obs);
            buf.task_ids.extend_from_slice(&self.state.task_ids);
            let x = self.input(ac, &mut features)?;
            let mu = ac.mean(&x, par);
            let v = ac.value(&x, par);
            let (a, lp) = match (cfg.noise_correlation, cfg.root_noise_correlation) {
                (None, None) => ac.sample(&mu, rng),
                (finger, root) => {
                    self.correlate_noise(finger.unwrap_or(0.0), root.unwrap_or(0.0), rng);
                    ac.actions_from_noise(&mu, &self.state.noise)
                }
            };
            for (o, s) in actions.iter_mut().zip(a.as_slice()) {
                *o = s.clamp(-cfg.clip_actions, cfg.clip_actions);
            }
            stats.policy_s += t_policy.elapsed().as_secs_f64();
            let t_sim = Instant::now();
            self.envs.step(&actions, &mut self.obs, &mut self.results)?;
            stats.sim_s += t_sim.elapsed().as_secs_f64();
            let mut rewards: Vec<f32> = self.results.iter().map(|r| r.reward.total).collect();
            for e in 0..n {
                self.state.actions[e]
                    .extend_from_slice(&actions[e * ACTION_DIM..(e + 1) * ACTION_DIM]);
                self.state.steps[e] += 1;
                self.episode_reward[e] += rewards[e] as f64;
                dones[e] = self.state.steps[e] >= self.state.lengths[e];
            }
            if dones.iter().any(|&d| d) {
                let x_final = self.input(ac, &mut features)?;
                let v_final = ac.value(&x_final, par);
                let mut ended_reward = 0.0f64;
                for e in (0..n).filter(|&e| dones[e]) {
                    rewards[e] += cfg.gamma * v_final[e];
                    stats.episodes += 1;
                    stats.successes += self.results[e].success as usize;
                    stats.sticky_successes += self.results[e].succeeded as usize;
                    ended_reward += self.episode_reward[e];
                    self.state.steps[e] = 0;
                    self.state.actions[e].clear();
                }
                stats.reward_sum += ended_reward;
            }
            buf.obs.extend_from_slice(x.as_slice());
            buf.actions.extend_from_slice(a.as_slice());
            buf.mean.extend_from_slice(mu.as_slice());
            buf.log_prob.extend_from_slice(&lp);
            buf.values.extend_from_slice(&v);
            buf.rewards.extend_from_slice(&rewards);
            buf.dones.extend_from_slice(&dones);
            stats.env_steps += n;
        }
        buf.last_values = if self.at_episode_boundary() {
            vec![0.0; n]
        } else {
            let x_last = self.input(ac, &mut features)?;
            let mut v = ac.value(&x_last, par);
            for (v, &s) in v.iter_mut().zip(&self.state.steps) {
                if s == 0 {
                    *v = 0.0;
                }
            }
            v
        };
        Ok(stats)
    }

    /// Runs one whole episode of every env for DAgger (Ross et al. 2011) with a [`Guide`] as the
    /// teacher: at the reset each env draws, with probability `beta`, whether the teacher's action is
    /// executed for this episode; the others execute the student's clipped mean action. Every sample
    /// stores the raw observation, the teacher's label (in `buf.actions`), the student's value and
    /// the reward (the time-limit end bootstrapped with `γ V`), so [`RolloutBuffer::compute_returns`]
    /// gives the critic's targets. `buf.steps` must be the episode length; starts and ends at an
    /// episode boundary.
    #[allow(clippy::too_many_arguments)]
    pub fn collect_guided(
        &mut self,
        student: &mut ActorCritic,
        guide: &mut dyn Guide,
        beta: f64,
        set: &TaskSet,
        buf: &mut RolloutBuffer,
        rng: &mut ChaCha8Rng,
        gamma: f32,
        par: Par,
    ) -> Result<EpisodeStats> {
        let n = self.len();
        assert!(
            self.at_episode_boundary() && buf.steps == self.episode_length,
            "guided collection runs whole episodes"
        );
        let mut stats = EpisodeStats::default();
        buf.clear();
        buf.log_std = student.log_std.value.as_slice().to_vec();
        let ids: Vec<usize> = (0..n)
            .map(|_| rng.random_range(0..set.tasks.len()))
            .collect();
        self.reset(&ids, set)?;
        let teacher_acts: Vec<bool> = (0..n).map(|_| rng.random_bool(beta)).collect();
        guide.reset(&self.envs);
        let mut labels = vec![0.0f32; n * ACTION_DIM];
        let mut actions = vec![0.0f32; n * ACTION_DIM];
        for t in 0..self.episode_length {
            student.norm.update(&self.obs);
            buf.raw_obs.extend_from_slice(&self.obs);
            buf.task_ids.extend_from_slice(&self.state.task_ids);
            guide.label(&self.envs, &self.obs, t, &mut labels);
            let x = student.normalized(&self.obs);
            let mu = student.mean(&x, par);
            let v = student.value(&x, par);
            for e in 0..n {
                let row = e * ACTION_DIM..(e + 1) * ACTION_DIM;
                if teacher_acts[e] {
                    actions[row.clone()].copy_from_slice(&labels[row]);
                } else {
                    for (o, m) in actions[row.clone()].iter_mut().zip(&mu.as_slice()[row]) {
                        *o = m.clamp(-1.0, 1.0);
                    }
                }
            }
            self.envs.step(&actions, &mut self.obs, &mut self.results)?;
            let mut rewards: Vec<f32> = self.results.iter().map(|r| r.reward.total).collect();
            for (acc, r) in self.episode_reward.iter_mut().zip(&rewards) {
                *acc += *r as f64;
            }
            let done = t + 1 == self.episode_length;
            if done {
                let v_final = student.value(&student.normalized(&self.obs), par);
                for (r, vf) in rewards.iter_mut().zip(&v_final) {
                    *r += gamma * vf;
                }
            }
            buf.obs.extend_from_slice(x.as_slice());
            buf.actions.extend_from_slice(&labels);
            buf.mean.extend_from_slice(mu.as_slice());
            buf.log_prob.extend(std::iter::repeat_n(0.0, n));
            buf.values.extend_from_slice(&v);
            buf.rewards.extend_from_slice(&rewards);
            buf.dones.extend(std::iter::repeat_n(done, n));
            stats.env_steps += n;
        }
        // Success and reward are counted over the student-executed episodes only (all of them when
        // beta = 0), so the log shows how the student does on its own.
        for e in (0..n).filter(|&e| !teacher_acts[e]) {
            stats.episodes += 1;
            stats.successes += self.results[e].success as usize;
            stats.sticky_successes += self.results[e].succeeded as usize;
            stats.reward_sum += self.episode_reward[e];
        }
        buf.last_values = vec![0.0; n];
        Ok(stats)
    }

    /// One control step of every env with actions from `act`, for learners that are not PPO (e.g.
    /// the vision student's DAgger, one step per update as Table 5): envs between episodes first
    /// reset to a task drawn uniformly from `set` with `rng` (envs in order); then
    /// `act(envs, obs, started, actions)` gets the raw observations (`[n, OBS_DIM]`), which envs
    /// have just started an episode, and writes the actions (`[n, ACTION_DIM]`, in `[-1, 1]`).
    /// Returns the counts of the episodes that ended with this step and which envs they were.
    pub fn step_with(
        &mut self,
        set: &TaskSet,
        rng: &mut ChaCha8Rng,
        act: &mut StepActions<'_>,
    ) -> Result<(EpisodeStats, Vec<bool>)> {
        let n = self.len();
        let started: Vec<bool> = self.state.steps.iter().map(|&s| s == 0).collect();
        if started.iter().any(|&m| m) {
            for e in (0..n).filter(|&e| started[e]) {
                self.state.task_ids[e] = rng.random_range(0..set.tasks.len());
                self.state.lengths[e] = self.episode_length;
            }
            self.state.started = true;
            self.reset_masked(&started, set)?;
        }
        let mut actions = vec![0.0f32; n * ACTION_DIM];
        act(&self.envs, &self.obs, &started, &mut actions)?;
        for a in actions.iter_mut() {
            *a = a.clamp(-1.0, 1.0);
        }
        self.envs.step(&actions, &mut self.obs, &mut self.results)?;
        let mut stats = EpisodeStats {
            env_steps: n,
            ..Default::default()
        };
        let mut ended = vec![false; n];
        for e in 0..n {
            // Kept like `collect` does, so the runner state can rebuild a mid-episode env.
            self.state.actions[e].extend_from_slice(&actions[e * ACTION_DIM..(e + 1) * ACTION_DIM]);
            self.episode_reward[e] += self.results[e].reward.total as f64;
            self.state.steps[e] += 1;
            if self.state.steps[e] >= self.state.lengths[e] {
                ended[e] = true;
                self.state.actions[e].clear();
                stats.episodes += 1;
                stats.successes += self.results[e].success as usize;
                stats.sticky_successes += self.results[e].succeeded as usize;
                stats.reward_sum += self.episode_reward[e];
                self.state.steps[e] = 0;
            }
        }
        Ok((stats, ended))
    }

    /// Runs every task of `set` once with `policy`, `N` at a time (the last batch padded with repeats
    /// whose results are dropped). Leaves the runner at an episode boundary.
    pub fn evaluate(
        &mut self,
        policy: &mut dyn BatchPolicy,
        set: &TaskSet,
    ) -> Result<EpisodeStats> {
        self.evaluate_with(set, &mut |_, obs, _, actions| policy.act(obs, actions))
    }

    /// [`EnvRunner::evaluate`] with a policy that also reads the envs (e.g. to render the point
    /// cloud a vision policy acts on); `act`'s third argument is `true` for every env at an
    /// episode's first step.
    pub fn evaluate_with(
        &mut self,
        set: &TaskSet,
        act: &mut StepActions<'_>,
    ) -> Result<EpisodeStats> {
        Ok(self.evaluate_tasks_with(set, act)?.0)
    }

    /// [`EnvRunner::evaluate`], also returning each task's outcome (in task order).
    pub fn evaluate_tasks(
        &mut self,
        policy: &mut dyn BatchPolicy,
        set: &TaskSet,
    ) -> Result<(EpisodeStats, Vec<TaskOutcome>)> {
        self.evaluate_tasks_with(set, &mut |_, obs, _, actions| policy.act(obs, actions))
    }

    /// [`EnvRunner::evaluate_with`], also returning each task's outcome (in task order).
    pub fn evaluate_tasks_with(
        &mut self,
        set: &TaskSet,
        act: &mut StepActions<'_>,
    ) -> Result<(EpisodeStats, Vec<TaskOutcome>)> {
        let n = self.len();
        let mut stats = EpisodeStats::default();
        let mut outcomes = Vec::with_capacity(set.tasks.len());
        let mut actions = vec![0.0f32; n * ACTION_DIM];
        // Evaluation lifts to the env config's target, whatever a curriculum trained toward.
        self.state.lift_heights.clear();
        let all: Vec<usize> = (0..set.tasks.len()).collect();
        for chunk in all.chunks(n) {
            let ids: Vec<usize> = (0..n).map(|i| chunk[i.min(chunk.len() - 1)]).collect();
            self.reset(&ids, set)?;
            for t in 0..self.episode_length {
                let started = vec![t == 0; n];
                act(&self.envs, &self.obs, &started, &mut actions)?;
                self.envs.step(&actions, &mut self.obs, &mut self.results)?;
                for (acc, r) in self.episode_reward.iter_mut().zip(&self.results) {
                    *acc += r.reward.total as f64;
                }
            }
            let live = chunk.len();
            outcomes.extend(self.results[..live].iter().map(|r| TaskOutcome {
                success: r.success,
                sticky: r.succeeded,
            }));
            stats.episodes += live;
            stats.successes += self.results[..live].iter().filter(|r| r.success).count();
            stats.sticky_successes += self.results[..live].iter().filter(|r| r.succeeded).count();
            stats.reward_sum += self.episode_reward[..live].iter().sum::<f64>();
            stats.env_steps += live * self.episode_length;
        }
        Ok((stats, outcomes))
    }
}
