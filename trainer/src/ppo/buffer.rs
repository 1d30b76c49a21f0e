//! The rollout storage of one PPO update: `T` steps × `N` envs, stored step-major
//! (`index = t · N + env`).

/// Everything collected in one rollout, plus the advantages and returns computed from it.
#[derive(Clone, Debug, Default)]
pub struct RolloutBuffer {
    /// Rollout steps `T`.
    pub steps: usize,
    /// Environments `N`.
    pub envs: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Normalised observations the policy saw, `[T·N, obs_dim]`.
    pub obs: Vec<f32>,
    /// The raw observations before normalisation, `[T·N, obs_dim]` (teachers read these with their
    /// own normalisers during distillation).
    pub raw_obs: Vec<f32>,
    /// Index of the task (in the task set) each sample's env was running, `T·N` values.
    pub task_ids: Vec<usize>,
    /// Sampled (unclipped) actions, `[T·N, act_dim]`.
    pub actions: Vec<f32>,
    /// Mean actions `μ(s)` at collection time, `[T·N, act_dim]`.
    pub mean: Vec<f32>,
    /// `log σ` at collection time (`act_dim` values; constant within a rollout).
    pub log_std: Vec<f32>,
    /// `log π_old(a | s)`, `T·N` values.
    pub log_prob: Vec<f32>,
    /// `V_old(s)`, `T·N` values.
    pub values: Vec<f32>,
    /// Rewards (time-limit ends already carry `γ V(s_final)`), `T·N` values.
    pub rewards: Vec<f32>,
    /// The episode ended after this step, `T·N` flags.
    pub dones: Vec<bool>,
    /// `V(s_T)` of the state after the last step, `N` values (unused where `done` at `T − 1`).
    pub last_values: Vec<f32>,
    /// GAE advantages, filled by the update.
    pub advantages: Vec<f32>,
    /// GAE returns `A + V_old`, filled by the update.
    pub returns: Vec<f32>,
}

impl RolloutBuffer {
    /// An empty buffer for `steps × envs` samples.
    pub fn new(steps: usize, envs: usize, obs_dim: usize, act_dim: usize) -> Self {
        RolloutBuffer {
            steps,
            envs,
            obs_dim,
            act_dim,
            ..Default::default()
        }
    }

    /// The samples one step before and one step after sample `i` in the same env and episode,
    /// where they are in this rollout (`None` at the rollout's ends and across an episode end).
    pub fn episode_neighbours(&self, i: usize) -> [Option<usize>; 2] {
        let (t, n) = (i / self.envs, self.envs);
        let prev = (t > 0 && !self.dones[i - n]).then(|| i - n);
        let next = (t + 1 < self.steps && !self.dones[i]).then_some(i + n);
        [prev, next]
    }

    /// Forgets the previous rollout (keeps the allocations).
    pub fn clear(&mut self) {
        self.obs.clear();
        self.raw_obs.clear();
        self.task_ids.clear();
        self.actions.clear();
        self.mean.clear();
        self.log_prob.clear();
        self.values.clear();
        self.rewards.clear();
        self.dones.clear();
        self.last_values.clear();
    }

    /// Fills [`Self::advantages`] and [`Self::returns`] by GAE (γ, λ) over the stored rollout.
    pub fn compute_returns(&mut self, gamma: f32, lambda: f32) -> crate::Result<()> {
        let n = self.len();
        self.advantages.resize(n, 0.0);
        self.returns.resize(n, 0.0);
        super::gae(
            &self.rewards,
            &self.values,
            &self.dones,
            &self.last_values,
            self.envs,
            gamma,
            lambda,
            &mut self.advantages,
            &mut self.returns,
        )
    }

    /// Samples stored so far.
    pub fn len(&self) -> usize {
        self.log_prob.len()
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.log_prob.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_neighbours_stay_inside_the_rollout_and_the_episode() {
        // 3 steps × 2 envs, step-major; env 0's episode ends after step 1.
        let mut buf = RolloutBuffer::new(3, 2, 1, 1);
        buf.dones = vec![false, false, true, false, false, false];
        assert_eq!(buf.episode_neighbours(0), [None, Some(2)]);
        assert_eq!(buf.episode_neighbours(2), [Some(0), None]);
        assert_eq!(buf.episode_neighbours(4), [None, None]);
        assert_eq!(buf.episode_neighbours(1), [None, Some(3)]);
        assert_eq!(buf.episode_neighbours(3), [Some(1), Some(5)]);
        assert_eq!(buf.episode_neighbours(5), [Some(3), None]);
    }
}
