//! Runs policies in a batch of grasping envs: PPO rollouts and evaluation episodes.
//!
//! Episodes of all envs run in lockstep (every env resets together, with tasks drawn from the
//! run's RNG), so the end of an episode is a point where the whole training state is the networks,
//! the optimiser, the normaliser and the RNG: that is where checkpoints are taken, and a resumed run
//! continues bit-identically.

use std::sync::Arc;

use faer::Par;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::hand::HandModel;
use unidex_sim::observation::{layout, ACTION_DIM, GEOMETRY_DIM, OBS_DIM};
use unidex_sim::{EnvConfig, StepResult, Task, VecEnv};

use crate::ppo::{ActorCritic, RolloutBuffer};
use crate::tasks::TaskSet;
use crate::Result;

/// Maps a batch of raw observations (`[n, OBS_DIM]`) to actions (`[n, ACTION_DIM]`, in `[-1, 1]`).
pub trait BatchPolicy {
    /// Writes the actions for `obs` into `actions`.
    fn act(&mut self, obs: &[f32], actions: &mut [f32]) -> Result<()>;
}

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

/// Counts from a rollout or an evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeStats {
    /// Episodes that ended.
    pub episodes: usize,
    /// Of those, episodes whose object was at the lift target at the last step (sec. 5.1).
    pub successes: usize,
    /// Sum of the episodes' total rewards.
    pub reward_sum: f64,
    /// Control steps taken (summed over envs).
    pub env_steps: usize,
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

    /// Mean episode reward (0 when none ended).
    pub fn mean_reward(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            self.reward_sum / self.episodes as f64
        }
    }
}

/// `N` lockstepped grasping envs.
pub struct EnvRunner {
    envs: VecEnv,
    obs: Vec<f32>,
    results: Vec<StepResult>,
    episode_reward: Vec<f64>,
    task_ids: Vec<usize>,
    step: usize,
    episode_length: usize,
}

impl EnvRunner {
    /// `n` envs of `cfg` with the shared hand `model`.
    pub fn new(n: usize, cfg: &EnvConfig, model: Arc<HandModel>) -> Self {
        EnvRunner {
            envs: VecEnv::new(n, cfg, model),
            obs: vec![0.0; n * OBS_DIM],
            results: Vec::with_capacity(n),
            episode_reward: vec![0.0; n],
            task_ids: vec![0; n],
            step: 0,
            episode_length: cfg.episode_length,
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

    /// True between episodes (the next rollout starts by resetting every env).
    pub fn at_episode_boundary(&self) -> bool {
        self.step == 0
    }

    /// Index (into the task set's tasks) of the task each env is running.
    pub fn task_ids(&self) -> &[usize] {
        &self.task_ids
    }

    /// Resets env `i` to task `ids[i]` of `set`, with its geometry feature when the set has them.
    fn reset(&mut self, ids: &[usize], set: &TaskSet) -> Result<()> {
        let tasks: Vec<Task> = ids.iter().map(|&i| set.tasks[i]).collect();
        self.envs.reset_all(&tasks, &set.objects, &mut self.obs)?;
        if let Some(f) = &set.features {
            for (e, &t) in ids.iter().enumerate() {
                let z: [f32; GEOMETRY_DIM] = f[t * GEOMETRY_DIM..(t + 1) * GEOMETRY_DIM]
                    .try_into()
                    .expect("GEOMETRY_DIM values");
                self.envs.env_mut(e).set_geometry_feature(&z);
                self.obs[e * OBS_DIM + layout::GEOMETRY.start..e * OBS_DIM + layout::GEOMETRY.end]
                    .copy_from_slice(&z);
            }
        }
        self.task_ids.copy_from_slice(ids);
        self.episode_reward.iter_mut().for_each(|r| *r = 0.0);
        Ok(())
    }

    /// Collects `buf.steps` steps of every env with actions sampled from `ac` (PPO's rollout phase).
    ///
    /// At an episode boundary the envs first reset to tasks drawn uniformly from `set` with `rng`.
    /// The normaliser is updated with each step's raw observations before they are normalised. A time-limit
    /// end adds `γ V(s_final)` to the last reward (the episode is truncated, not terminated).
    #[allow(clippy::too_many_arguments)]
    pub fn collect(
        &mut self,
        ac: &mut ActorCritic,
        set: &TaskSet,
        buf: &mut RolloutBuffer,
        rng: &mut ChaCha8Rng,
        gamma: f32,
        clip_actions: f32,
        par: Par,
    ) -> Result<EpisodeStats> {
        let n = self.len();
        let mut stats = EpisodeStats::default();
        buf.clear();
        buf.log_std = ac.log_std.value.as_slice().to_vec();
        let mut actions = vec![0.0f32; n * ACTION_DIM];
        for _ in 0..buf.steps {
            if self.step == 0 {
                let ids: Vec<usize> = (0..n)
                    .map(|_| rng.random_range(0..set.tasks.len()))
                    .collect();
                self.reset(&ids, set)?;
            }
            ac.norm.update(&self.obs);
            buf.raw_obs.extend_from_slice(&self.obs);
            buf.task_ids.extend_from_slice(&self.task_ids);
            let x = ac.normalized(&self.obs);
            let mu = ac.mean(&x, par);
            let v = ac.value(&x, par);
            let (a, lp) = ac.sample(&mu, rng);
            for (o, s) in actions.iter_mut().zip(a.as_slice()) {
                *o = s.clamp(-clip_actions, clip_actions);
            }
            self.envs.step(&actions, &mut self.obs, &mut self.results)?;
            self.step += 1;
            let done = self.step >= self.episode_length;
            let mut rewards: Vec<f32> = self.results.iter().map(|r| r.reward.total).collect();
            for (acc, r) in self.episode_reward.iter_mut().zip(&rewards) {
                *acc += *r as f64;
            }
            if done {
                let v_final = ac.value(&ac.normalized(&self.obs), par);
                for (r, vf) in rewards.iter_mut().zip(&v_final) {
                    *r += gamma * vf;
                }
                stats.episodes += n;
                stats.successes += self.results.iter().filter(|r| r.success).count();
                stats.reward_sum += self.episode_reward.iter().sum::<f64>();
                self.step = 0;
            }
            buf.obs.extend_from_slice(x.as_slice());
            buf.actions.extend_from_slice(a.as_slice());
            buf.mean.extend_from_slice(mu.as_slice());
            buf.log_prob.extend_from_slice(&lp);
            buf.values.extend_from_slice(&v);
            buf.rewards.extend_from_slice(&rewards);
            buf.dones.extend(std::iter::repeat_n(done, n));
            stats.env_steps += n;
        }
        buf.last_values = if self.step == 0 {
            vec![0.0; n]
        } else {
            ac.value(&ac.normalized(&self.obs), par)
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
            self.step == 0 && buf.steps == self.episode_length,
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
            buf.task_ids.extend_from_slice(&self.task_ids);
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
            stats.reward_sum += self.episode_reward[e];
        }
        buf.last_values = vec![0.0; n];
        self.step = 0;
        Ok(stats)
    }

    /// Runs every task of `set` once with `policy`, `N` at a time (the last batch padded with repeats
    /// whose results are dropped). Leaves the runner at an episode boundary.
    pub fn evaluate(
        &mut self,
        policy: &mut dyn BatchPolicy,
        set: &TaskSet,
    ) -> Result<EpisodeStats> {
        let n = self.len();
        let mut stats = EpisodeStats::default();
        let mut actions = vec![0.0f32; n * ACTION_DIM];
        let all: Vec<usize> = (0..set.tasks.len()).collect();
        for chunk in all.chunks(n) {
            let ids: Vec<usize> = (0..n).map(|i| chunk[i.min(chunk.len() - 1)]).collect();
            self.reset(&ids, set)?;
            for _ in 0..self.episode_length {
                policy.act(&self.obs, &mut actions)?;
                self.envs.step(&actions, &mut self.obs, &mut self.results)?;
                for (acc, r) in self.episode_reward.iter_mut().zip(&self.results) {
                    *acc += r.reward.total as f64;
                }
            }
            let live = chunk.len();
            stats.episodes += live;
            stats.successes += self.results[..live].iter().filter(|r| r.success).count();
            stats.reward_sum += self.episode_reward[..live].iter().sum::<f64>();
            stats.env_steps += live * self.episode_length;
        }
        self.step = 0;
        Ok(stats)
    }
}
