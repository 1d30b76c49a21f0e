//! A learning-rate floor that drops once the task is found (not in the papers or the released code).
//!
//! Measured on the one-task recipe (docs/results.md): the released floor of 1e-5 makes every seed
//! find the lift, but the policy then keeps moving and drops the object before the last step; the
//! floor of 1e-6 keeps a grasp once found, but on some seeds the lift is never found. This state
//! bounds the KL-adaptive rate below by `ppo.lr_min_explore` until an exponential mean of the
//! training episodes' sticky success reaches `ppo.lr_switch_success`, then by `ppo.lr_min` for the
//! rest of the run (latched: a later dip does not raise it again).
//!
//! Its switch is also the "task found" signal of the options that wait for it (the KL-target
//! anneal, `smoothness_after_switch`, `std_anneal_after_switch`: [`PpoConfig::watches_success_switch`]),
//! which read `switched_at` through [`PpoConfig::scheduled`] and [`PpoConfig::std_cap_at`].

use serde::{Deserialize, Serialize};

use super::PpoConfig;

/// Where the floor stands; part of a checkpoint's `state.json`, so a resumed run switches at the
/// same iteration as an uninterrupted one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LrFloor {
    /// Exponential mean of the sticky success (0..1) of the training episodes seen so far, with a
    /// time constant of `ppo.lr_switch_episodes` episodes.
    pub success_mean: f64,
    /// Env steps (summed over envs) at the end of the iteration that reached the threshold; `None`
    /// while the exploration floor holds.
    pub switched_at: Option<u64>,
}

impl LrFloor {
    /// The floor the next update uses: `cfg.lr_min_explore` until the switch, `cfg.lr_min` after it
    /// (and always without `lr_min_explore`).
    pub fn floor(&self, cfg: &PpoConfig) -> f32 {
        match (cfg.lr_min_explore, self.switched_at) {
            (Some(explore), None) => explore,
            _ => cfg.lr_min,
        }
    }

    /// Folds in the `episodes` training episodes that ended in one iteration, `sticky` of them
    /// successful at some step: with `a = 1 − exp(−episodes / τ)` (τ = `cfg.lr_switch_episodes`),
    /// `m ← m + a·(sticky / episodes − m)`; latches the switch at `env_steps` once `m` reaches
    /// `cfg.lr_switch_success`. A no-op when no option watches the switch (`cfg.lr_min_explore`,
    /// `cfg.desired_kl_final`) or after it.
    pub fn observe(&mut self, cfg: &PpoConfig, episodes: usize, sticky: usize, env_steps: u64) {
        if !cfg.watches_success_switch() || self.switched_at.is_some() || episodes == 0 {
            return;
        }
        let rate = sticky as f64 / episodes as f64;
        let a = 1.0 - (-(episodes as f64) / cfg.lr_switch_episodes as f64).exp();
        self.success_mean += a * (rate - self.success_mean);
        if self.success_mean >= cfg.lr_switch_success as f64 {
            self.switched_at = Some(env_steps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> PpoConfig {
        PpoConfig {
            lr_min: 1e-6,
            lr_min_explore: Some(1e-5),
            lr_switch_success: 0.5,
            lr_switch_episodes: 10.0,
            ..PpoConfig::default()
        }
    }

    #[test]
    fn the_floor_holds_until_the_mean_reaches_the_threshold_then_latches() {
        let cfg = cfg();
        let mut f = LrFloor::default();
        assert_eq!(f.floor(&cfg), 1e-5);
        // 5 episodes, 2 sticky: m = (1 - e^-0.5) * 0.4 = 0.157, below 0.5.
        f.observe(&cfg, 5, 2, 100);
        let expected = (1.0 - (-0.5f64).exp()) * 0.4;
        assert!(
            (f.success_mean - expected).abs() < 1e-12,
            "{}",
            f.success_mean
        );
        assert_eq!((f.switched_at, f.floor(&cfg)), (None, 1e-5));
        // Iterations without ended episodes change nothing.
        f.observe(&cfg, 0, 0, 200);
        assert!((f.success_mean - expected).abs() < 1e-12);
        let mut steps = 200;
        while f.switched_at.is_none() {
            steps += 100;
            assert!(steps < 10_000, "never switched");
            f.observe(&cfg, 5, 5, steps);
        }
        assert!(f.success_mean >= 0.5);
        assert_eq!((f.switched_at, f.floor(&cfg)), (Some(steps), 1e-6));
        // Latched: failures afterwards neither move the mean nor raise the floor again.
        let after = f;
        f.observe(&cfg, 50, 0, steps + 100);
        assert_eq!(f, after);
    }

    #[test]
    fn without_an_exploration_floor_the_floor_is_lr_min_and_nothing_is_tracked() {
        let cfg = PpoConfig::default();
        let mut f = LrFloor::default();
        f.observe(&cfg, 5, 5, 100);
        assert_eq!(f, LrFloor::default());
        assert_eq!(f.floor(&cfg), cfg.lr_min);
    }
}
