//! The PPO actor-critic: a Gaussian policy with a learned state-independent log-std, a value network,
//! and the running observation normaliser the policy owns (UniDexGrasp++ sec. 4.1, Table 5).

use faer::Par;
use rand_chacha::ChaCha8Rng;

use super::{PpoConfig, RunningNorm};
use crate::nn::{normal, Init, Layer, Mlp, Param, Parameters, Tensor};

/// `ln √(2π)`, the per-dimension constant of the Gaussian log-density.
pub const LN_SQRT_2PI: f32 = 0.918_938_5;

/// Leading action channels that drive the hand's root (3 force + 3 torque, `docs/sim.md`).
pub const ROOT_CHANNELS: usize =
    unidex_sim::observation::ACTION_DIM - unidex_sim::observation::NUM_FINGER_JOINTS;

/// Actor `μ(s)` and critic `V(s)`, separate MLPs with ELU (Table 5: 1024, 1024, 512, 512), and
/// `log σ`, one learned value per action dimension (initial `σ = init_std`, 0.8; the first
/// [`ROOT_CHANNELS`] `root_init_std` when set).
///
/// Both networks read the *normalised* observation `clip((s − mean) / std, ±5)` of [`Self::norm`].
#[derive(Clone, Debug)]
pub struct ActorCritic {
    /// Mean action network, `obs → act` (output head initialised orthogonally with gain 0.01).
    pub actor: Mlp,
    /// Value network, `obs → 1` (output head gain 1).
    pub critic: Mlp,
    /// `log σ`, shape `[1, act]`.
    pub log_std: Param,
    /// Running observation normaliser, exported with the actor.
    pub norm: RunningNorm,
    /// Running mean and variance of the returns when `PpoConfig::normalize_value` is on: the
    /// critic's output is then `(V − m) / s` (see [`Self::value_affine`]).
    pub value_norm: Option<RunningNorm>,
}

impl ActorCritic {
    /// A fresh actor-critic for `obs_dim` inputs and `act_dim` actions, initialised from `rng`.
    pub fn new(obs_dim: usize, act_dim: usize, cfg: &PpoConfig, rng: &mut ChaCha8Rng) -> Self {
        let actor = Mlp::new(
            obs_dim,
            &cfg.hidden,
            act_dim,
            Init::Orthogonal { gain: 0.01 },
            rng,
        );
        let critic = Mlp::new(obs_dim, &cfg.hidden, 1, Init::Orthogonal { gain: 1.0 }, rng);
        let mut log_std = vec![cfg.init_std.ln(); act_dim];
        if let Some(root) = cfg.root_init_std {
            let n_root = ROOT_CHANNELS.min(act_dim);
            log_std[..n_root].fill(root.ln());
        }
        let log_std = Param::new(Tensor::from_vec(1, act_dim, log_std));
        ActorCritic {
            actor,
            critic,
            log_std,
            norm: RunningNorm::new(obs_dim, cfg.clip_observations),
            value_norm: cfg.normalize_value.then(|| RunningNorm::new(1, f32::MAX)),
        }
    }

    /// `(m, s)` of the value normalisation (`V = m + s · critic(x)`); `(0, 1)` without it.
    pub fn value_affine(&self) -> (f32, f32) {
        match &self.value_norm {
            Some(n) => (n.mean[0] as f32, (n.var[0] + 1e-8).sqrt() as f32),
            None => (0.0, 1.0),
        }
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.actor.inputs()
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.actor.outputs()
    }

    /// Normalises raw observations (row-major `[n, obs_dim]`) into a tensor with the current statistics.
    pub fn normalized(&self, raw: &[f32]) -> Tensor {
        let mut x = raw.to_vec();
        self.norm.normalize(&mut x);
        Tensor::from_vec(raw.len() / self.obs_dim(), self.obs_dim(), x)
    }

    /// Mean actions `μ(x)` for a normalised batch `x` (`[n, act]`).
    pub fn mean(&mut self, x: &Tensor, par: Par) -> Tensor {
        self.actor.forward(x, par).clone()
    }

    /// The deterministic policy on raw observations (`[n, obs_dim]`): normalise, `μ`, clip to `[-1, 1]`
    /// (the env's action range). Returns `[n, act]` row-major.
    pub fn mean_action(&mut self, raw: &[f32], par: Par) -> Vec<f32> {
        let x = self.normalized(raw);
        let mut a = self.mean(&x, par).into_vec();
        a.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0));
        a
    }

    /// Values `V(x)` in reward units for a normalised batch `x` (`n` values).
    pub fn value(&mut self, x: &Tensor, par: Par) -> Vec<f32> {
        let mut v = self.critic.forward(x, par).as_slice().to_vec();
        if self.value_norm.is_some() {
            let (m, s) = self.value_affine();
            v.iter_mut().for_each(|v| *v = m + s * *v);
        }
        v
    }

    /// Sets `σ` of every action dimension to `std` (log σ = ln std).
    pub fn set_std(&mut self, std: f32) {
        self.log_std.value.as_mut_slice().fill(std.ln());
    }

    /// Caps `σ` of each action dimension at `caps[j]` (a smaller σ is kept).
    pub fn cap_std(&mut self, caps: &[f32]) {
        for (l, c) in self.log_std.value.as_mut_slice().iter_mut().zip(caps) {
            *l = l.min(c.ln());
        }
    }

    /// `σ` per action dimension.
    pub fn std(&self) -> Vec<f32> {
        self.log_std
            .value
            .as_slice()
            .iter()
            .map(|l| l.exp())
            .collect()
    }

    /// Samples `a = μ + σ ε`, `ε ~ N(0, I)` drawn row by row from `rng`; returns the actions and their
    /// log-densities `log π(a | s)`.
    pub fn sample(&self, mean: &Tensor, rng: &mut ChaCha8Rng) -> (Tensor, Vec<f32>) {
        let eps: Vec<f32> = (0..mean.rows() * mean.cols())
            .map(|_| normal(rng) as f32)
            .collect();
        self.actions_from_noise(mean, &eps)
    }

    /// `a = μ + σ ε` for given standard-normal noise `ε` (`[n, act]` row-major, e.g. the correlated
    /// noise of `PpoConfig::noise_correlation`), with `log π(a | s) = Σ_j −½ ε_j² − log σ_j − ln √(2π)`.
    pub fn actions_from_noise(&self, mean: &Tensor, eps: &[f32]) -> (Tensor, Vec<f32>) {
        assert_eq!(eps.len(), mean.rows() * mean.cols(), "one ε per action");
        let std = self.std();
        let log_std = self.log_std.value.as_slice();
        let mut actions = Tensor::zeros(mean.rows(), mean.cols());
        let mut logp = Vec::with_capacity(mean.rows());
        for (r, eps) in eps.chunks_exact(mean.cols().max(1)).enumerate() {
            let mut lp = 0.0f32;
            for (j, (a, &mu)) in actions.row_mut(r).iter_mut().zip(mean.row(r)).enumerate() {
                *a = mu + std[j] * eps[j];
                lp += -0.5 * eps[j] * eps[j] - log_std[j] - LN_SQRT_2PI;
            }
            logp.push(lp);
        }
        (actions, logp)
    }
}

/// `log N(a; μ, σ²) = Σ_j −½((a_j − μ_j)/σ_j)² − log σ_j − ln √(2π)` for one sample.
pub fn gaussian_log_prob(action: &[f32], mean: &[f32], log_std: &[f32]) -> f32 {
    let mut lp = 0.0f32;
    for j in 0..action.len() {
        let z = (action[j] - mean[j]) * (-log_std[j]).exp();
        lp += -0.5 * z * z - log_std[j] - LN_SQRT_2PI;
    }
    lp
}

/// `KL(N(μ_old, σ_old²) ‖ N(μ_new, σ_new²))` summed over action dimensions, for one sample:
/// `Σ_j log(σ_new/σ_old) + (σ_old² + (μ_old − μ_new)²) / (2σ_new²) − ½`.
pub fn gaussian_kl(
    mu_old: &[f32],
    log_std_old: &[f32],
    mu_new: &[f32],
    log_std_new: &[f32],
) -> f32 {
    let mut kl = 0.0f32;
    for j in 0..mu_old.len() {
        let (so, sn) = (log_std_old[j].exp(), log_std_new[j].exp());
        let d = mu_old[j] - mu_new[j];
        kl += log_std_new[j] - log_std_old[j] + (so * so + d * d) / (2.0 * sn * sn) - 0.5;
    }
    kl
}

impl Parameters for ActorCritic {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        let p = |n: &str| crate::nn::join_name(prefix, n);
        self.actor.visit_params(&p("actor"), f);
        self.critic.visit_params(&p("critic"), f);
        f(&p("log_std"), &self.log_std);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        let p = |n: &str| crate::nn::join_name(prefix, n);
        self.actor.visit_params_mut(&p("actor"), f);
        self.critic.visit_params_mut(&p("critic"), f);
        f(&p("log_std"), &mut self.log_std);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn sampled_log_prob_matches_the_closed_form() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cfg = PpoConfig {
            hidden: vec![8],
            ..Default::default()
        };
        let ac = ActorCritic::new(5, 3, &cfg, &mut rng);
        let mean = Tensor::from_vec(2, 3, vec![0.1, -0.2, 0.3, 0.0, 0.5, -0.5]);
        let (a, lp) = ac.sample(&mean, &mut rng);
        for r in 0..2 {
            let want = gaussian_log_prob(a.row(r), mean.row(r), ac.log_std.value.as_slice());
            assert!((lp[r] - want).abs() < 1e-5, "{} vs {want}", lp[r]);
        }
        assert!((ac.std()[0] - 0.8).abs() < 1e-6);
    }

    #[test]
    fn root_init_std_sets_only_the_six_root_channels() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cfg = PpoConfig {
            hidden: vec![8],
            root_init_std: Some(0.3),
            ..PpoConfig::default()
        };
        let ac = ActorCritic::new(10, 24, &cfg, &mut rng);
        let std = ac.std();
        assert!(
            std[..ROOT_CHANNELS].iter().all(|&s| (s - 0.3).abs() < 1e-6),
            "{std:?}"
        );
        assert!(
            std[ROOT_CHANNELS..].iter().all(|&s| (s - 0.8).abs() < 1e-6),
            "{std:?}"
        );
        let plain = ActorCritic::new(
            10,
            24,
            &PpoConfig {
                root_init_std: None,
                ..cfg
            },
            &mut rng,
        );
        assert!(plain.std().iter().all(|&s| (s - 0.8).abs() < 1e-6));
    }

    #[test]
    fn kl_is_zero_for_equal_and_matches_a_hand_computed_case() {
        assert_eq!(gaussian_kl(&[0.3], &[0.1], &[0.3], &[0.1]), 0.0);
        // σ_old = 1, σ_new = e^0.5, Δμ = 1: 0.5 + (1 + 1) / (2e) − 0.5 = 1/e.
        let kl = gaussian_kl(&[1.0], &[0.0], &[0.0], &[0.5]);
        assert!((kl - (-1.0f32).exp()).abs() < 1e-6, "{kl}");
    }
}
