//! PPO hyper-parameters (UniDexGrasp++ Table 5).

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use super::LrFloor;
use crate::error::{Result, TrainError};

/// PPO settings; defaults are the paper's Table 5 values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Parallel environments. Default 64 (the paper uses 1,024 in Isaac Gym).
    pub num_envs: usize,
    /// Rollout steps per env per update. Default 8.
    pub rollout_steps: usize,
    /// Learning epochs per update. Default 5.
    pub epochs: usize,
    /// Minibatches per epoch. Default 4.
    pub minibatches: usize,
    /// PPO clip range ε. Default 0.2.
    pub clip_range: f32,
    /// Discount γ. Default 0.96.
    pub gamma: f32,
    /// GAE parameter λ. Default 0.95.
    pub gae_lambda: f32,
    /// Entropy coefficient. Default 0.
    pub entropy_coef: f32,
    /// Weight `c_b` of the action-bounds loss `c_b (1/B) Σ_i Σ_j (max(|μ_ij| − c_a, 0))²` with
    /// `c_a = clip_actions`: it pulls the mean action back inside the range the env executes. Without
    /// it nothing stops a mean from drifting past the clip (every sample beyond it executes the same
    /// action), and a channel whose mean sits past the clip no longer explores. Isaac Gym's PPO
    /// (rl_games) has it as `bounds_loss_coef`; not in the paper or the released code. Default 0.
    pub bounds_loss_coef: f32,
    /// Weight `c_s` of the temporal smoothness loss `c_s (1/B) Σ_i Σ_{k ∈ {i−1, i+1}} ‖μ(s_i) −
    /// μ_old(s_k)‖²` over the neighbouring steps `k` of the same episode within the rollout, with
    /// the neighbours' means as collected (no gradient through them). It pulls each mean action
    /// toward its neighbours' and so damps a mean action that flips sign from step to step: the
    /// bang-bang chatter of the one-task policies (docs/results.md), which the exploration noise
    /// hides in training and the mean-action policy (and a real hand) cannot hide. The temporal
    /// term of CAPS (Mysore et al. 2021, "Regularizing action policies for smooth control"), here
    /// against the collected means; not in the paper or the released code. Default 0.
    #[serde(default)]
    pub smoothness_coef: f32,
    /// Apply the smoothness loss only from the success switch of [`super::LrFloor`] on (the mean
    /// sticky training success reaching `lr_switch_success`): measured, the loss from the first
    /// iteration kept the one-task policy from finding the lift (docs/results.md), while the
    /// chatter it removes is what drops the object once found. Default false (from the start).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub smoothness_after_switch: bool,
    /// Value-loss coefficient. Default 1.0 (the released code: 2.0).
    pub value_coef: f32,
    /// Clip the value loss (`max((V − R)², (V_old + clip(V − V_old, ±ε) − R)²)`); `false` gives
    /// the plain squared error of the released code. Default true.
    pub clip_value: bool,
    /// Value normalisation: the critic predicts `(V − m) / s` with `m`, `s²` the running mean and
    /// variance of the GAE returns (updated with every rollout's returns before its update), and
    /// the value loss, its clip `ε` and the reported `value_loss` are in those normalised units;
    /// [`super::ActorCritic::value`] still returns `V` in reward units. Without it the ±ε value clip
    /// acts on raw returns (tens of reward units here), so the critic can follow a jump of the
    /// returns — the first lifts — only ε per update. rl_games' `normalize_value`; not in the paper
    /// or the released code. Default false.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub normalize_value: bool,
    /// Global gradient-norm clip. Default 1.0.
    pub max_grad_norm: f32,
    /// Initial learning rate. Default 3e-4.
    pub learning_rate: f32,
    /// Desired KL of the adaptive learning-rate schedule. Default 0.016, the value of the
    /// released UniDexGrasp code; Table 5 prints 0.16. Set `0` to keep the rate fixed.
    pub desired_kl: f32,
    /// Lower bound of the adaptive learning rate. Default 1e-6 (the released code: 1e-5).
    pub lr_min: f32,
    /// Upper bound of the adaptive learning rate. Default 1e-2.
    pub lr_max: f32,
    /// Learning-rate floor while the task is still being found ([`super::LrFloor`]; not in the
    /// papers or the released code): when set, the adaptive rate is bounded below by this value
    /// until the mean sticky training success reaches `lr_switch_success`, then by `lr_min`.
    /// Expected `lr_min <= lr_min_explore <= lr_max`. Default unset (`lr_min` throughout).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lr_min_explore: Option<f32>,
    /// Mean sticky training success (0..1] at which `lr_min_explore` gives way to `lr_min`.
    /// Default 0.5.
    #[serde(skip_serializing_if = "is_default_switch_success")]
    pub lr_switch_success: f32,
    /// Time constant (episodes) of that mean's exponential average. Default 128.
    #[serde(skip_serializing_if = "is_default_switch_episodes")]
    pub lr_switch_episodes: f32,
    /// Initial policy standard deviation (learned log-std). Default 0.8.
    pub init_std: f32,
    /// Initial σ of the six root channels (actions 0..3 force, 3..6 torque) when set; the finger
    /// channels keep `init_std`. A smaller root σ keeps exploration near the object (the rig probe:
    /// wrist drift 0.88 m at σ 0.8, 0.38 m at σ 0.3, `docs/results.md`). Not in the paper or the
    /// released code. Default unset (every channel `init_std`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub root_init_std: Option<f32>,
    /// Temporally correlated exploration of the fingers: per env and finger channel the noise of
    /// `a = μ + σ ε` follows `ε_t = ρ ε_{t−1} + √(1 − ρ²) ξ_t`, `ξ_t ~ N(0, 1)` (a fresh `ε` at each
    /// episode start), so each `ε_t` is still N(0, 1) and the stored log-probabilities are those of
    /// the Gaussian policy; a finger then explores by sustained closings over about `1/(1 − ρ)`
    /// control steps instead of white-noise chatter. The six root channels keep white noise unless
    /// `root_noise_correlation` is set (on the default rig the root integrates force, so correlated
    /// force noise would carry the wrist away). Not in the paper
    /// or the released code (their noise is white, as unset here). Expected `0 ≤ ρ < 1`. Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_correlation: Option<f32>,
    /// Temporally correlated exploration of the six root channels, `ε_t = ρ ε_{t−1} + √(1 − ρ²) ξ_t`
    /// as for the fingers above, with its own ρ. Meant for the damped, velocity-like root
    /// (`[env.physics.actuators] root_linear_damping = 100`): there a root action is close to a
    /// wrist velocity, so correlated noise explores by sustained moves of a few centimetres (e.g. a
    /// rise while the fingers hold) instead of white-noise jitter that averages out. Not in the paper
    /// or the released code. Expected `0 ≤ ρ < 1`. Default unset (white root noise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub root_noise_correlation: Option<f32>,
    /// Keep a running mean and variance of the observations and normalise with them; `false`
    /// feeds the raw observations (only clipped), as the released code does. Default true.
    pub normalize_observations: bool,
    /// Observation clip after normalisation. Default 5.
    pub clip_observations: f32,
    /// Action clip. Default 1.
    pub clip_actions: f32,
    /// Hidden layer widths of actor and critic (ELU). Default [1024, 1024, 512, 512].
    pub hidden: Vec<usize>,
    /// Start each env's first episode at a random step in `[0, episode_length)` (seeded), so
    /// envs run out of phase and every rollout mixes all phases of an episode, as the released
    /// code does; afterwards every env resets on its own when its episode ends. Default false
    /// (all envs reset together).
    pub desync_episodes: bool,
    /// Lift-target curriculum (not in the papers or the released code): when set, an episode that
    /// starts after `s` env steps of this run lifts toward a target `h(s)` above the object's settled
    /// height, `h(s) = h₀ + (h₁ − h₀)·min(1, s / lift_ramp_steps)` with `h₀` this value (m) and `h₁`
    /// the env's `lift_height` (0.2 m). Reward and training success read the episode's own target,
    /// so early in the ramp a grasp that lifts a few centimetres already earns the released
    /// reward's bonus (`d_goal ≤ λ₀`); evaluation always uses `h₁`. Expected `0 < h₀`. Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lift_height_start: Option<f32>,
    /// Exploration-σ ceiling (not in the papers or the released code): when set, after every
    /// update each channel's σ is capped at `σ_max(s) = σ₀ + (σ₁ − σ₀)·min(1, s / std_anneal_steps)`
    /// after `s` env steps, with `σ₀` the channel's initial σ (`init_std`, or `root_init_std` for the
    /// root) and `σ₁` this value; the learned σ may be smaller. Meant to bring the stochastic policy
    /// PPO trains close to the mean-action policy that is evaluated. Expected `0 < σ₁`. Default
    /// unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub std_final: Option<f32>,
    /// Env steps over which the σ ceiling falls from `σ₀` to `std_final`. Expected > 0 when
    /// `std_final` is set. Default 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub std_anneal_steps: u64,
    /// Start the σ ceiling's fall at the success switch of [`super::LrFloor`] instead of at step 0
    /// (`s` above counts env steps from the switch; no ceiling before it). Meant to leave the
    /// search for the lift untouched (measured: the ceiling from step 0 kept a seed from finding
    /// it) and then to make the mean action hold what the noisy policy holds: a finger's contact
    /// force is zero short of the object and grows past it, so the noisy policy squeezes harder on
    /// average than its mean (docs/results.md). Default false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub std_anneal_after_switch: bool,
    /// KL-target anneal once the task is found (not in the papers or the released code): when set,
    /// from the iteration at which the mean sticky training success reaches `lr_switch_success`
    /// (the switch of [`super::LrFloor`]) the KL-adaptive schedule's target falls geometrically,
    /// `kl(s) = desired_kl · (desired_kl_final / desired_kl)^min(1, (s − s_switch) / kl_anneal_steps)`.
    /// The adaptive rate holds every update at about the KL target for the whole run (measured:
    /// 0.02 per minibatch from the first iteration to the last, whatever the floor), so the policy
    /// never settles; this lets it settle once it succeeds, as a decaying learning rate does in
    /// plain PPO. Expected `0 < desired_kl_final <= desired_kl`. Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub desired_kl_final: Option<f32>,
    /// Env steps over which the KL target falls to `desired_kl_final` after the switch. Expected
    /// > 0 when `desired_kl_final` is set. Default 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub kl_anneal_steps: u64,
    /// A longer discount once the task is found (not in the papers or the released code): when
    /// set, from the success switch of [`super::LrFloor`] (as `desired_kl_final`) the discount
    /// used by GAE and by the time-limit bootstrap rises linearly,
    /// `γ(s) = gamma + (gamma_final − gamma)·min(1, (s − s_switch) / gamma_anneal_steps)`.
    /// Why: with γ = 0.96 a step 70 control steps before a slip carries 0.96⁷⁰ ≈ 0.06 of it, so
    /// the grasp chosen at the lift is hardly credited with the drop at the end of the
    /// episode; γ = 0.99 from the start kept the one-task policy from finding the lift
    /// (docs/results.md). Expected `gamma <= gamma_final <= 1`. Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma_final: Option<f32>,
    /// Training start jitter `[m, degrees]` (not in the papers; the released code randomises the
    /// object's pose instead): when set, every training episode starts the hand at an offset drawn
    /// as evaluation draws its starts ([`unidex_sim::Task::with_start_jitter`]: a shift of up to
    /// `m` metres and a rotation of up to `degrees` about the wrist), from the rollout's stream, so
    /// the stochastic policy trains on the spread of starts its mean action is evaluated on
    /// (`tasks.eval_start_jitter`). Expected `m >= 0` and `0 <= degrees <= 180`. Default unset
    /// (every episode from the task's own start).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_jitter: Option<[f32; 2]>,
    /// Env steps over which γ rises to `gamma_final` after the switch. Expected > 0 when
    /// `gamma_final` is set. Default 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub gamma_anneal_steps: u64,
    /// Env steps (summed over envs) over which the lift target rises from `lift_height_start` to
    /// the env's `lift_height`. Expected > 0 when `lift_height_start` is set. Default 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub lift_ramp_steps: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

fn is_default_switch_success(v: &f32) -> bool {
    *v == 0.5
}

fn is_default_switch_episodes(v: &f32) -> bool {
    *v == 128.0
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            num_envs: 64,
            rollout_steps: 8,
            epochs: 5,
            minibatches: 4,
            clip_range: 0.2,
            gamma: 0.96,
            gae_lambda: 0.95,
            entropy_coef: 0.0,
            bounds_loss_coef: 0.0,
            smoothness_coef: 0.0,
            smoothness_after_switch: false,
            value_coef: 1.0,
            clip_value: true,
            normalize_value: false,
            max_grad_norm: 1.0,
            learning_rate: 3e-4,
            desired_kl: 0.016,
            lr_min: 1e-6,
            lr_max: 1e-2,
            lr_min_explore: None,
            lr_switch_success: 0.5,
            lr_switch_episodes: 128.0,
            init_std: 0.8,
            root_init_std: None,
            noise_correlation: None,
            root_noise_correlation: None,
            normalize_observations: true,
            clip_observations: 5.0,
            clip_actions: 1.0,
            hidden: vec![1024, 1024, 512, 512],
            desync_episodes: false,
            lift_height_start: None,
            lift_ramp_steps: 0,
            std_final: None,
            std_anneal_steps: 0,
            std_anneal_after_switch: false,
            desired_kl_final: None,
            kl_anneal_steps: 0,
            gamma_final: None,
            gamma_anneal_steps: 0,
            start_jitter: None,
        }
    }
}

/// Largest rollout batch a config may ask for (`num_envs × rollout_steps`, 2^24 samples: the
/// buffer alone would then hold tens of GB of observations).
pub const MAX_BATCH: usize = 1 << 24;

impl PpoConfig {
    /// The lift target (m above the settled object) of an episode that starts after `env_steps`
    /// env steps, with the env's own target `full` (m): `None` without the lift-target curriculum
    /// (every episode then uses `full`), else `h(s)` of [`PpoConfig::lift_height_start`] (in `f64`,
    /// so every machine computes the same bits).
    pub fn lift_height_at(&self, env_steps: u64, full: f32) -> Option<f32> {
        let h0 = self.lift_height_start? as f64;
        let f = (env_steps as f64 / self.lift_ramp_steps.max(1) as f64).min(1.0);
        Some((h0 + (full as f64 - h0) * f) as f32)
    }

    /// The σ ceiling of each of `act_dim` channels after `env_steps` env steps
    /// ([`PpoConfig::std_final`]; `None` without it), in `f64` so every machine computes the same
    /// bits.
    /// With `std_anneal_after_switch` the fall starts at `switched_at` (no ceiling before it).
    pub fn std_cap_at(
        &self,
        switched_at: Option<u64>,
        env_steps: u64,
        act_dim: usize,
    ) -> Option<Vec<f32>> {
        let last = self.std_final? as f64;
        let from = if self.std_anneal_after_switch {
            switched_at?
        } else {
            0
        };
        let s = env_steps.saturating_sub(from);
        let f = (s as f64 / self.std_anneal_steps.max(1) as f64).min(1.0);
        let n_root = super::ROOT_CHANNELS.min(act_dim);
        Some(
            (0..act_dim)
                .map(|j| {
                    let first = match self.root_init_std {
                        Some(r) if j < n_root => r,
                        _ => self.init_std,
                    } as f64;
                    (first + (last - first) * f) as f32
                })
                .collect(),
        )
    }

    /// The settings of the next update after `env_steps` env steps with the success switch in
    /// `switch`: the learning-rate floor ([`LrFloor::floor`]), the KL target
    /// ([`PpoConfig::desired_kl_at`]), the smoothness weight ([`PpoConfig::smoothness_coef_at`])
    /// and the discount ([`PpoConfig::gamma_at`]) as scheduled; `self` unchanged (borrowed) where
    /// no schedule moves them.
    pub fn scheduled(&self, switch: &LrFloor, env_steps: u64) -> Cow<'_, PpoConfig> {
        let lr_min = switch.floor(self);
        let desired_kl = self.desired_kl_at(switch.switched_at, env_steps);
        let smoothness_coef = self.smoothness_coef_at(switch.switched_at);
        let gamma = self.gamma_at(switch.switched_at, env_steps);
        if lr_min == self.lr_min
            && desired_kl == self.desired_kl
            && smoothness_coef == self.smoothness_coef
            && gamma == self.gamma
        {
            Cow::Borrowed(self)
        } else {
            Cow::Owned(PpoConfig {
                lr_min,
                desired_kl,
                smoothness_coef,
                gamma,
                ..self.clone()
            })
        }
    }

    /// The discount of the rollout and update after `env_steps` env steps when the success
    /// switch latched at `switched_at` ([`PpoConfig::gamma_final`]; `gamma` without it or before
    /// the switch), in `f64` so every machine computes the same bits.
    pub fn gamma_at(&self, switched_at: Option<u64>, env_steps: u64) -> f32 {
        match (self.gamma_final, switched_at) {
            (Some(last), Some(at)) => {
                let f = (env_steps.saturating_sub(at) as f64
                    / self.gamma_anneal_steps.max(1) as f64)
                    .min(1.0);
                let first = self.gamma as f64;
                (first + (last as f64 - first) * f) as f32
            }
            _ => self.gamma,
        }
    }

    /// The KL target of the update after `env_steps` env steps when the success switch latched at
    /// `switched_at` ([`PpoConfig::desired_kl_final`]; `desired_kl` without it or before the
    /// switch), in `f64` so every machine computes the same bits.
    pub fn desired_kl_at(&self, switched_at: Option<u64>, env_steps: u64) -> f32 {
        match (self.desired_kl_final, switched_at) {
            (Some(last), Some(at)) => {
                let f = (env_steps.saturating_sub(at) as f64 / self.kl_anneal_steps.max(1) as f64)
                    .min(1.0);
                let first = self.desired_kl as f64;
                (first * (last as f64 / first).powf(f)) as f32
            }
            _ => self.desired_kl,
        }
    }

    /// Whether the success switch of [`super::LrFloor`] is watched: some option acts on it.
    pub fn watches_success_switch(&self) -> bool {
        self.lr_min_explore.is_some()
            || self.desired_kl_final.is_some()
            || self.gamma_final.is_some()
            || self.smoothness_after_switch
            || self.std_anneal_after_switch
    }

    /// The smoothness weight of the next update: `smoothness_coef`, or 0 before the switch with
    /// `smoothness_after_switch`.
    pub fn smoothness_coef_at(&self, switched_at: Option<u64>) -> f32 {
        if self.smoothness_after_switch && switched_at.is_none() {
            0.0
        } else {
            self.smoothness_coef
        }
    }

    /// The first option set here that only the grasp trainer's loop implements (the lift-target
    /// curriculum, the switched learning-rate floor, the σ ceiling), as `(field, what it is)`;
    /// a loop without them (the FPM expert) refuses such a config rather than ignore it.
    pub fn grasp_only_option(&self) -> Option<(&'static str, &'static str)> {
        if self.lift_height_start.is_some() {
            Some(("ppo.lift_height_start", "the lift-target curriculum"))
        } else if self.lr_min_explore.is_some() {
            Some(("ppo.lr_min_explore", "the switched learning-rate floor"))
        } else if self.std_final.is_some() {
            Some(("ppo.std_final", "the σ ceiling"))
        } else if self.desired_kl_final.is_some() {
            Some(("ppo.desired_kl_final", "the KL-target anneal"))
        } else if self.gamma_final.is_some() {
            Some((
                "ppo.gamma_final",
                "the discount rise from the success switch",
            ))
        } else if self.smoothness_after_switch {
            Some((
                "ppo.smoothness_after_switch",
                "the smoothness loss from the success switch",
            ))
        } else if self.start_jitter.is_some() {
            Some(("ppo.start_jitter", "the training start jitter"))
        } else {
            None
        }
    }

    /// Checks value ranges; errors name the field.
    pub fn validate(&self, source_name: &str) -> Result<()> {
        let bad = |field: &str, message: &str| {
            Err(TrainError::Config {
                source_name: source_name.into(),
                field: format!("ppo.{field}"),
                message: message.into(),
            })
        };
        if self.num_envs == 0 || self.rollout_steps == 0 || self.epochs == 0 {
            return bad("num_envs/rollout_steps/epochs", "expected positive counts");
        }
        let batch = self.num_envs.checked_mul(self.rollout_steps);
        if batch.is_none_or(|b| b > MAX_BATCH) {
            return bad(
                "num_envs",
                &format!("expected num_envs × rollout_steps ≤ {MAX_BATCH} samples per batch"),
            );
        }
        if self.minibatches == 0
            || !(self.num_envs * self.rollout_steps).is_multiple_of(self.minibatches)
        {
            return bad("minibatches", "must divide num_envs × rollout_steps");
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad("gamma", "γ and λ must lie in [0, 1]");
        }
        if self
            .root_init_std
            .is_some_and(|s| !(s > 0.0 && s.is_finite()))
        {
            return bad(
                "root_init_std",
                "expected a positive, finite standard deviation",
            );
        }
        match self.lift_height_start {
            Some(h) if !(h > 0.0 && h.is_finite()) => {
                return bad("lift_height_start", "expected a positive height in metres")
            }
            Some(_) if self.lift_ramp_steps == 0 => {
                return bad(
                    "lift_ramp_steps",
                    "expected a positive number of env steps with lift_height_start",
                )
            }
            None if self.lift_ramp_steps > 0 => {
                return bad(
                    "lift_ramp_steps",
                    "has no effect without lift_height_start (the ramp's first height)",
                )
            }
            _ => {}
        }
        if let Some([m, deg]) = self.start_jitter {
            if !(m >= 0.0 && m.is_finite() && (0.0..=180.0).contains(&deg)) {
                return bad(
                    "start_jitter",
                    "expected [m >= 0, 0..=180 degrees] (the hand's start shift and rotation)",
                );
            }
        }
        if !(self.bounds_loss_coef >= 0.0 && self.bounds_loss_coef.is_finite()) {
            return bad("bounds_loss_coef", "expected a finite weight >= 0");
        }
        if !(self.smoothness_coef >= 0.0 && self.smoothness_coef.is_finite()) {
            return bad(
                "smoothness_coef",
                "expected a finite weight >= 0 (0 turns it off)",
            );
        }
        if self.smoothness_after_switch && self.smoothness_coef == 0.0 {
            return bad(
                "smoothness_after_switch",
                "has no effect without smoothness_coef > 0",
            );
        }
        if self
            .noise_correlation
            .is_some_and(|r| !(0.0..1.0).contains(&r))
        {
            return bad("noise_correlation", "expected 0 <= ρ < 1");
        }
        if self
            .root_noise_correlation
            .is_some_and(|r| !(0.0..1.0).contains(&r))
        {
            return bad("root_noise_correlation", "expected 0 <= ρ < 1");
        }
        if !(self.learning_rate > 0.0) || !(self.init_std > 0.0) || !(self.clip_range > 0.0) {
            return bad(
                "learning_rate",
                "learning_rate, init_std and clip_range must be positive",
            );
        }
        if !(self.lr_min > 0.0 && self.lr_max >= self.lr_min && self.lr_max.is_finite()) {
            return bad("lr_min", "expected 0 < lr_min <= lr_max");
        }
        if !(self.learning_rate >= self.lr_min && self.learning_rate <= self.lr_max) {
            return bad(
                "learning_rate",
                "expected lr_min <= learning_rate <= lr_max",
            );
        }
        if self
            .lr_min_explore
            .is_some_and(|f| !(f >= self.lr_min && f <= self.lr_max))
        {
            return bad(
                "lr_min_explore",
                "expected lr_min <= lr_min_explore <= lr_max",
            );
        }
        if !(self.lr_switch_success > 0.0 && self.lr_switch_success <= 1.0) {
            return bad("lr_switch_success", "expected 0 < lr_switch_success <= 1");
        }
        if !(self.lr_switch_episodes > 0.0 && self.lr_switch_episodes.is_finite()) {
            return bad(
                "lr_switch_episodes",
                "expected a positive number of episodes",
            );
        }
        if self.std_final.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
            return bad("std_final", "expected a positive σ");
        }
        if self.std_anneal_after_switch && self.std_final.is_none() {
            return bad("std_anneal_after_switch", "has no effect without std_final");
        }
        if self.std_final.is_some() != (self.std_anneal_steps > 0) {
            return bad(
                "std_anneal_steps",
                "expected > 0 with std_final, and 0 without it",
            );
        }
        if self
            .desired_kl_final
            .is_some_and(|k| !(k > 0.0 && k <= self.desired_kl && k.is_finite()))
        {
            return bad(
                "desired_kl_final",
                "expected 0 < desired_kl_final <= desired_kl (the adaptive schedule needs desired_kl > 0)",
            );
        }
        if self.desired_kl_final.is_some() != (self.kl_anneal_steps > 0) {
            return bad(
                "kl_anneal_steps",
                "expected > 0 with desired_kl_final, and 0 without it",
            );
        }
        if self
            .gamma_final
            .is_some_and(|g| !(g >= self.gamma && g <= 1.0))
        {
            return bad(
                "gamma_final",
                "expected gamma <= gamma_final <= 1 (the discount rises after the switch)",
            );
        }
        if self.gamma_final.is_some() != (self.gamma_anneal_steps > 0) {
            return bad(
                "gamma_anneal_steps",
                "expected > 0 with gamma_final, and 0 without it",
            );
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", "expected at least one positive layer width");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `cfg` fails validation with an error naming `field` and the config file.
    fn assert_refused(cfg: &PpoConfig, field: &str) {
        let e = cfg.validate("c.toml").unwrap_err().to_string();
        assert!(e.contains(field) && e.contains("c.toml"), "{e}");
    }

    #[test]
    fn a_batch_too_large_or_overflowing_is_refused_naming_num_envs() {
        for num_envs in [usize::MAX / 2, MAX_BATCH] {
            let cfg = PpoConfig {
                num_envs,
                ..PpoConfig::default()
            };
            assert_refused(&cfg, "ppo.num_envs");
        }
        assert!(PpoConfig::default().validate("c.toml").is_ok());
    }

    #[test]
    fn the_kl_target_falls_geometrically_after_the_switch_and_bad_settings_name_their_field() {
        let cfg = PpoConfig {
            desired_kl: 0.016,
            desired_kl_final: Some(0.002),
            kl_anneal_steps: 1000,
            ..PpoConfig::default()
        };
        assert!(cfg.validate("c.toml").is_ok());
        assert!(cfg.watches_success_switch());
        // Before the switch, and without the option: the configured target.
        assert_eq!(cfg.desired_kl_at(None, 5000), 0.016);
        assert_eq!(PpoConfig::default().desired_kl_at(Some(0), 5000), 0.016);
        // Switched at 2000: 0.016 there, the geometric mean half-way, 0.002 from 3000 on.
        assert_eq!(cfg.desired_kl_at(Some(2000), 2000), 0.016);
        let mid = cfg.desired_kl_at(Some(2000), 2500);
        assert!((mid - (0.016f32 * 0.002).sqrt()).abs() < 1e-7, "{mid}");
        assert_eq!(cfg.desired_kl_at(Some(2000), 3000), 0.002);
        assert_eq!(cfg.desired_kl_at(Some(2000), 9000), 0.002);
        for (last, steps, field) in [
            (Some(0.0), 1000, "ppo.desired_kl_final"),
            (Some(0.05), 1000, "ppo.desired_kl_final"),
            (Some(f32::NAN), 1000, "ppo.desired_kl_final"),
            (Some(0.002), 0, "ppo.kl_anneal_steps"),
            (None, 1000, "ppo.kl_anneal_steps"),
        ] {
            let bad = PpoConfig {
                desired_kl_final: last,
                kl_anneal_steps: steps,
                ..cfg.clone()
            };
            assert_refused(&bad, field);
        }
    }

    #[test]
    fn the_discount_rises_linearly_after_the_switch_and_bad_settings_name_their_field() {
        let cfg = PpoConfig {
            gamma: 0.96,
            gamma_final: Some(0.99),
            gamma_anneal_steps: 1000,
            ..PpoConfig::default()
        };
        assert!(cfg.validate("c.toml").is_ok() && cfg.watches_success_switch());
        assert_eq!(cfg.gamma_at(None, 5000), 0.96);
        assert_eq!(PpoConfig::default().gamma_at(Some(0), 5000), 0.96);
        assert_eq!(cfg.gamma_at(Some(2000), 2000), 0.96);
        let mid = cfg.gamma_at(Some(2000), 2500);
        assert!((mid - 0.975).abs() < 1e-6, "{mid}");
        assert_eq!(cfg.gamma_at(Some(2000), 3000), 0.99);
        assert_eq!(cfg.gamma_at(Some(2000), 9000), 0.99);
        // The scheduled config carries it (and borrows before the switch).
        let before = cfg.scheduled(&super::super::LrFloor::default(), 5000);
        assert!(matches!(before, Cow::Borrowed(_)));
        for (last, steps, field) in [
            (Some(0.9), 1000, "ppo.gamma_final"),
            (Some(1.01), 1000, "ppo.gamma_final"),
            (Some(f32::NAN), 1000, "ppo.gamma_final"),
            (Some(0.99), 0, "ppo.gamma_anneal_steps"),
            (None, 1000, "ppo.gamma_anneal_steps"),
        ] {
            let bad = PpoConfig {
                gamma_final: last,
                gamma_anneal_steps: steps,
                ..cfg.clone()
            };
            assert_refused(&bad, field);
        }
    }

    #[test]
    fn the_training_start_jitter_is_checked_naming_its_field() {
        for (jitter, ok) in [
            ([0.01, 3.0], true),
            ([0.0, 0.0], true),
            ([-0.01, 3.0], false),
            ([f32::NAN, 3.0], false),
            ([0.01, 181.0], false),
            ([0.01, f32::INFINITY], false),
        ] {
            let cfg = PpoConfig {
                start_jitter: Some(jitter),
                ..PpoConfig::default()
            };
            match cfg.validate("c.toml") {
                Ok(()) => assert!(ok, "{jitter:?} accepted"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(!ok && e.contains("ppo.start_jitter"), "{jitter:?}: {e}");
                }
            }
        }
    }

    #[test]
    fn the_smoothness_loss_can_wait_for_the_switch() {
        let cfg = PpoConfig {
            smoothness_coef: 0.1,
            smoothness_after_switch: true,
            ..PpoConfig::default()
        };
        assert!(cfg.validate("c.toml").is_ok() && cfg.watches_success_switch());
        assert_eq!(cfg.smoothness_coef_at(None), 0.0);
        assert_eq!(cfg.smoothness_coef_at(Some(10)), 0.1);
        let always = PpoConfig {
            smoothness_after_switch: false,
            ..cfg.clone()
        };
        assert_eq!(always.smoothness_coef_at(None), 0.1);
        let idle = PpoConfig {
            smoothness_coef: 0.0,
            ..cfg
        };
        let e = idle.validate("c.toml").unwrap_err().to_string();
        assert!(e.contains("ppo.smoothness_after_switch"), "{e}");
    }

    #[test]
    fn loss_weights_must_be_finite_and_non_negative_naming_their_field() {
        for (bounds, smooth, field) in [
            (-1.0, 0.0, "ppo.bounds_loss_coef"),
            (0.0, -0.1, "ppo.smoothness_coef"),
            (0.0, f32::INFINITY, "ppo.smoothness_coef"),
        ] {
            let cfg = PpoConfig {
                bounds_loss_coef: bounds,
                smoothness_coef: smooth,
                ..PpoConfig::default()
            };
            assert_refused(&cfg, field);
        }
    }

    #[test]
    fn the_exploration_floor_and_its_switch_are_checked_naming_their_field() {
        let ok = PpoConfig {
            lr_min_explore: Some(1e-5),
            ..PpoConfig::default()
        };
        assert!(ok.validate("c.toml").is_ok());
        for (explore, success, episodes, field) in [
            (Some(1e-7), 0.5, 128.0, "ppo.lr_min_explore"),
            (Some(1.0), 0.5, 128.0, "ppo.lr_min_explore"),
            (Some(f32::NAN), 0.5, 128.0, "ppo.lr_min_explore"),
            (None, 0.0, 128.0, "ppo.lr_switch_success"),
            (None, 1.5, 128.0, "ppo.lr_switch_success"),
            (None, 0.5, 0.0, "ppo.lr_switch_episodes"),
            (None, 0.5, f32::INFINITY, "ppo.lr_switch_episodes"),
        ] {
            let bad = PpoConfig {
                lr_min_explore: explore,
                lr_switch_success: success,
                lr_switch_episodes: episodes,
                ..PpoConfig::default()
            };
            assert_refused(&bad, field);
        }
    }

    #[test]
    fn the_std_ceiling_falls_linearly_per_channel_and_bad_settings_name_their_field() {
        let cfg = PpoConfig {
            init_std: 0.8,
            root_init_std: Some(0.4),
            std_final: Some(0.2),
            std_anneal_steps: 1000,
            ..PpoConfig::default()
        };
        assert!(cfg.validate("c.toml").is_ok());
        assert_eq!(PpoConfig::default().std_cap_at(None, 10, 24), None);
        let at = |s| cfg.std_cap_at(None, s, 24).unwrap();
        assert_eq!(at(0)[0], 0.4);
        assert_eq!(at(0)[6], 0.8);
        assert!((at(500)[0] - 0.3).abs() < 1e-6 && (at(500)[23] - 0.5).abs() < 1e-6);
        assert_eq!(at(1000), vec![0.2; 24]);
        assert_eq!(at(9000), vec![0.2; 24]);
        // From the switch: no ceiling before it, then the same fall counted from the switch step.
        let after = PpoConfig {
            std_anneal_after_switch: true,
            ..cfg.clone()
        };
        assert!(after.validate("c.toml").is_ok() && after.watches_success_switch());
        assert_eq!(after.std_cap_at(None, 5000, 24), None);
        assert_eq!(after.std_cap_at(Some(4000), 4000, 24), Some(at(0)));
        assert_eq!(after.std_cap_at(Some(4000), 4500, 24), Some(at(500)));
        let e = PpoConfig {
            std_anneal_after_switch: true,
            ..PpoConfig::default()
        }
        .validate("c.toml")
        .unwrap_err()
        .to_string();
        assert!(e.contains("ppo.std_anneal_after_switch"), "{e}");
        for (last, steps, field) in [
            (Some(0.0), 1000, "ppo.std_final"),
            (Some(f32::NAN), 1000, "ppo.std_final"),
            (Some(0.2), 0, "ppo.std_anneal_steps"),
            (None, 1000, "ppo.std_anneal_steps"),
        ] {
            let bad = PpoConfig {
                std_final: last,
                std_anneal_steps: steps,
                ..PpoConfig::default()
            };
            assert_refused(&bad, field);
        }
    }

    #[test]
    fn the_lift_ramp_rises_linearly_to_the_env_target_and_bad_settings_name_their_field() {
        let cfg = PpoConfig {
            lift_height_start: Some(0.08),
            lift_ramp_steps: 1000,
            ..PpoConfig::default()
        };
        assert!(cfg.validate("c.toml").is_ok());
        assert_eq!(PpoConfig::default().lift_height_at(500, 0.2), None);
        assert_eq!(cfg.lift_height_at(0, 0.2), Some(0.08));
        let mid = cfg.lift_height_at(500, 0.2).unwrap();
        assert!((mid - 0.14).abs() < 1e-6, "{mid}");
        assert_eq!(cfg.lift_height_at(1000, 0.2), Some(0.2));
        assert_eq!(cfg.lift_height_at(5000, 0.2), Some(0.2));
        for (start, steps, field) in [
            (Some(0.0), 1000, "ppo.lift_height_start"),
            (Some(f32::NAN), 1000, "ppo.lift_height_start"),
            (Some(0.08), 0, "ppo.lift_ramp_steps"),
            (None, 1000, "ppo.lift_ramp_steps"),
        ] {
            let bad = PpoConfig {
                lift_height_start: start,
                lift_ramp_steps: steps,
                ..PpoConfig::default()
            };
            assert_refused(&bad, field);
        }
    }
}
