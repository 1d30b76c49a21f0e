//! One PPO update (Schulman et al. 2017) on a collected rollout: advantages, then minibatch epochs of
//! the clipped surrogate with a (by default clipped) value loss and the KL-adaptive learning rate.

use faer::Par;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::actor_critic::{gaussian_kl, gaussian_log_prob, ActorCritic};
use super::{PpoConfig, RolloutBuffer};
use crate::nn::{Adam, Layer, Mlp, Parameters, Tensor};
use crate::Result;

/// What one update did (means over its minibatches).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Clipped surrogate loss `−E[min(r A, clip(r, 1 ± ε) A)]`.
    pub policy_loss: f32,
    /// Clipped value loss `E[max((V − R)², (V_clip − R)²)]`.
    pub value_loss: f32,
    /// Approximate `KL(π_old ‖ π_new)` measured before each minibatch step.
    pub kl: f32,
    /// Fraction of samples whose ratio left `[1 − ε, 1 + ε]`.
    pub clip_fraction: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
    /// Learning rate after the update.
    pub learning_rate: f32,
    /// Mean policy standard deviation after the update.
    pub mean_std: f32,
    /// Fraction of the rollout's mean-action components beyond `±clip_actions` (a channel there
    /// executes its clip whatever the noise, so it no longer explores).
    #[serde(default)]
    pub saturated_mean: f32,
    /// Chatter of the mean action: the fraction of (step, channel) pairs of the rollout, consecutive
    /// steps of one episode, whose clipped means differ by more than `clip_actions` (half the
    /// range; a bang-bang mean flipping between ±1 every step scores 1 on that channel).
    #[serde(default)]
    pub mean_chatter: f32,
    /// Temporal smoothness loss of the minibatches (0 unless `smoothness_coef > 0`).
    #[serde(default)]
    pub smoothness_loss: f32,
}

/// [`UpdateStats::mean_chatter`] of `buf`.
fn mean_chatter(buf: &RolloutBuffer, clip: f32) -> f32 {
    let ad = buf.act_dim;
    let (mut flips, mut pairs) = (0usize, 0usize);
    for i in 0..buf.len() {
        if let [_, Some(k)] = buf.episode_neighbours(i) {
            let (a, b) = (
                &buf.mean[i * ad..(i + 1) * ad],
                &buf.mean[k * ad..(k + 1) * ad],
            );
            for (x, y) in a.iter().zip(b) {
                flips += ((x.clamp(-clip, clip) - y.clamp(-clip, clip)).abs() > clip) as usize;
            }
            pairs += ad;
        }
    }
    flips as f32 / pairs.max(1) as f32
}

/// Fisher–Yates shuffle of `0..n` from `rng`.
pub fn permutation(n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        p.swap(i, j);
    }
    p
}

/// Normalises advantages to zero mean and unit variance over the whole rollout (sums in `f64`, in order).
fn normalize_advantages(adv: &mut [f32]) {
    let n = adv.len() as f64;
    let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / n;
    let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let inv = 1.0 / (var.sqrt() + 1e-8);
    for a in adv {
        *a = ((*a as f64 - mean) * inv) as f32;
    }
}

/// Runs GAE (γ, λ) on `buf`, then `cfg.epochs` passes over `cfg.minibatches` shuffled minibatches.
///
/// Per minibatch of size `B`, with `r = exp(log π − log π_old)` and normalised advantages `A`:
/// `L = −(1/B) Σ min(r A, clip(r, 1 − ε, 1 + ε) A)`
/// ` + c_v (1/B) Σ max((V − R)², (V_old + clip(V − V_old, ±ε) − R)²) − c_e H[π]`
/// ` + c_b (1/B) Σ Σ_j (max(|μ_j| − c_a, 0))²` (the bounds loss, `cfg.bounds_loss_coef`)
/// ` + c_s (1/B) Σ_i Σ_k ‖μ(s_i) − μ_old(s_k)‖²` over the same-episode neighbours `k` of each
/// sample (the temporal smoothness loss, `cfg.smoothness_coef`)
/// (with `cfg.clip_value = false` the value term is `c_v (1/B) Σ (V − R)²`),
/// gradients by hand (`∂ log π/∂μ = (a − μ)/σ²`, `∂ log π/∂ log σ = ((a − μ)/σ)² − 1`), global-norm
/// clipping and Adam. When `cfg.desired_kl > 0` the learning rate is divided by 1.5 when the minibatch KL
/// exceeds `2 · desired_kl` and multiplied by 1.5 when it is below `desired_kl / 2` (the schedule of the
/// released UniDexGrasp code), within `[cfg.lr_min, cfg.lr_max]`.
pub fn ppo_update(
    ac: &mut ActorCritic,
    adam: &mut Adam,
    buf: &mut RolloutBuffer,
    cfg: &PpoConfig,
    rng: &mut ChaCha8Rng,
    par: Par,
) -> Result<UpdateStats> {
    let n = buf.len();
    let saturated = buf
        .mean
        .iter()
        .filter(|m| m.abs() > cfg.clip_actions)
        .count();
    let chatter = mean_chatter(buf, cfg.clip_actions);
    buf.compute_returns(cfg.gamma, cfg.gae_lambda)?;
    normalize_advantages(&mut buf.advantages);
    if let Some(vn) = ac.value_norm.as_mut() {
        vn.update(&buf.returns);
    }
    let mb = n / cfg.minibatches;
    let mut stats = UpdateStats::default();
    let mut count = 0usize;
    let mut clipped = 0usize;
    for _ in 0..cfg.epochs {
        let perm = permutation(n, rng);
        for batch in perm.chunks_exact(mb) {
            // The loss pass runs on the parameters before this minibatch's step, so its KL is the one
            // the KL-adaptive learning rate reads (no separate forward pass for it).
            let loss = minibatch_loss_and_grad(ac, buf, batch, cfg, par);
            if cfg.desired_kl > 0.0 {
                if loss.kl > 2.0 * cfg.desired_kl as f64 {
                    adam.lr = (adam.lr / 1.5).max(cfg.lr_min);
                } else if loss.kl < 0.5 * cfg.desired_kl as f64 && loss.kl > 0.0 {
                    adam.lr = (adam.lr * 1.5).min(cfg.lr_max);
                }
            }
            let norm = adam.step(ac);
            stats.policy_loss += loss.policy as f32;
            stats.value_loss += loss.value as f32;
            stats.smoothness_loss += loss.smoothness as f32;
            stats.kl += loss.kl as f32;
            stats.grad_norm += norm;
            clipped += loss.clipped;
            count += 1;
        }
    }
    let c = count as f32;
    stats.policy_loss /= c;
    stats.value_loss /= c;
    stats.smoothness_loss /= c;
    stats.kl /= c;
    stats.grad_norm /= c;
    stats.clip_fraction = clipped as f32 / (count * mb) as f32;
    stats.learning_rate = adam.lr;
    stats.saturated_mean = saturated as f32 / buf.mean.len().max(1) as f32;
    stats.mean_chatter = chatter;
    let std = ac.std();
    stats.mean_std = std.iter().sum::<f32>() / std.len() as f32;
    Ok(stats)
}

/// The losses of one minibatch (means over its samples).
#[derive(Clone, Copy, Debug, Default)]
pub struct MinibatchLoss {
    /// Clipped surrogate `−(1/B) Σ min(r A, clip(r) A)`.
    pub policy: f64,
    /// Clipped value loss `(1/B) Σ max((V − R)², (V_clip − R)²)`.
    pub value: f64,
    /// Action-bounds loss `(1/B) Σ_i Σ_j (max(|μ_ij| − clip_actions, 0))²` (0 unless
    /// `bounds_loss_coef > 0`).
    pub bounds: f64,
    /// Temporal smoothness loss `(1/B) Σ_i Σ_k ‖μ(s_i) − μ_old(s_k)‖²` (0 unless
    /// `smoothness_coef > 0`).
    pub smoothness: f64,
    /// `c_v · value + policy − c_e · H + c_b · bounds + c_s · smoothness`, the loss the gradients
    /// are of.
    pub total: f64,
    /// `KL(π_old ‖ π)` of the minibatch.
    pub kl: f64,
    /// Samples whose ratio left `[1 − ε, 1 + ε]`.
    pub clipped: usize,
}

/// `(fa(actor), fc(critic))`: on a rayon `par` the two side by side (`rayon::join`), each with
/// sequential products, since at PPO's minibatch sizes (256 samples through 256-wide layers) faer's
/// threaded products gain nothing while actor and critic are two equal, independent halves of the
/// work; on `Par::Seq` one after the other. faer computes each output element from its whole inner
/// range in one thread, so both schedules give the same bits.
fn both<A: Send, C: Send>(
    par: Par,
    actor: &mut Mlp,
    critic: &mut Mlp,
    fa: impl FnOnce(&mut Mlp, Par) -> A + Send,
    fc: impl FnOnce(&mut Mlp, Par) -> C + Send,
) -> (A, C) {
    match par {
        Par::Seq => (fa(actor, par), fc(critic, par)),
        _ => rayon::join(|| fa(actor, Par::Seq), || fc(critic, Par::Seq)),
    }
}

fn gather(buf: &RolloutBuffer, batch: &[usize]) -> Tensor {
    let od = buf.obs_dim;
    let mut x = Tensor::zeros(batch.len(), od);
    for (r, &i) in batch.iter().enumerate() {
        x.row_mut(r).copy_from_slice(&buf.obs[i * od..(i + 1) * od]);
    }
    x
}

/// `KL(π_old ‖ π)` averaged over the samples `batch` of `buf` (sum in `f64`, in order).
pub fn minibatch_kl(ac: &mut ActorCritic, buf: &RolloutBuffer, batch: &[usize], par: Par) -> f64 {
    let ad = buf.act_dim;
    let mu = ac.actor.forward(&gather(buf, batch), par).clone();
    let log_std = ac.log_std.value.as_slice();
    batch
        .iter()
        .enumerate()
        .map(|(r, &i)| {
            gaussian_kl(
                &buf.mean[i * ad..(i + 1) * ad],
                &buf.log_std,
                mu.row(r),
                log_std,
            ) as f64
        })
        .sum::<f64>()
        / batch.len() as f64
}

/// Forward pass of actor and critic on the samples `batch` of `buf`, the PPO loss, and its gradients
/// with respect to every parameter (written into the parameters' gradients, which are zeroed first).
///
/// `∂ log π/∂μ = (a − μ)/σ²`, `∂ log π/∂ log σ = ((a − μ)/σ)² − 1`, `∂H/∂ log σ = 1`; the surrogate's
/// gradient flows through `r` unless the clipped term is the larger loss with `r` outside the clip
/// range, the value loss's through `V` unless the clipped term wins with `V − V_old` outside `±ε`.
pub fn minibatch_loss_and_grad(
    ac: &mut ActorCritic,
    buf: &RolloutBuffer,
    batch: &[usize],
    cfg: &PpoConfig,
    par: Par,
) -> MinibatchLoss {
    let (ad, b) = (buf.act_dim, batch.len());
    let eps = cfg.clip_range;
    let x = gather(buf, batch);
    let (mu, v) = both(
        par,
        &mut ac.actor,
        &mut ac.critic,
        |actor, p| actor.forward(&x, p).clone(),
        |critic, p| critic.forward(&x, p).as_slice().to_vec(),
    );
    let log_std = ac.log_std.value.as_slice().to_vec();
    // With value normalisation the critic's output, its old values and targets are all compared in
    // the normalised units of the returns.
    let vnorm = ac.value_norm.is_some().then(|| ac.value_affine());
    ac.zero_grad();
    let inv_b = 1.0 / b as f32;
    let mut dmu = Tensor::zeros(b, ad);
    let mut dv = Tensor::zeros(b, 1);
    let mut dlog_std = vec![0.0f32; ad];
    let mut out = MinibatchLoss::default();
    for (r, &i) in batch.iter().enumerate() {
        let a = &buf.actions[i * ad..(i + 1) * ad];
        out.kl += gaussian_kl(
            &buf.mean[i * ad..(i + 1) * ad],
            &buf.log_std,
            mu.row(r),
            &log_std,
        ) as f64;
        let lp = gaussian_log_prob(a, mu.row(r), &log_std);
        let ratio = (lp - buf.log_prob[i]).exp();
        let adv = buf.advantages[i];
        let rc = ratio.clamp(1.0 - eps, 1.0 + eps);
        let outside = rc != ratio;
        out.clipped += outside as usize;
        // max(−r A, −clip(r) A)
        let (l1, l2) = (-(ratio * adv), -(rc * adv));
        out.policy += l1.max(l2) as f64;
        let dlp = if l1 >= l2 || !outside {
            -adv * ratio * inv_b
        } else {
            0.0
        };
        for j in 0..ad {
            let inv_var = (-2.0 * log_std[j]).exp();
            let m = mu.get(r, j);
            let d = a[j] - m;
            let mut g = dlp * d * inv_var;
            if cfg.bounds_loss_coef > 0.0 {
                let over = (m.abs() - cfg.clip_actions).max(0.0);
                out.bounds += (over * over) as f64;
                g += cfg.bounds_loss_coef * 2.0 * over * m.signum() * inv_b;
            }
            dmu.row_mut(r)[j] = g;
            dlog_std[j] += dlp * (d * d * inv_var - 1.0);
        }
        if cfg.smoothness_coef > 0.0 {
            for k in buf.episode_neighbours(i).into_iter().flatten() {
                let old = &buf.mean[k * ad..(k + 1) * ad];
                for (j, &o) in old.iter().enumerate() {
                    let diff = mu.get(r, j) - o;
                    out.smoothness += (diff * diff) as f64;
                    dmu.row_mut(r)[j] += cfg.smoothness_coef * 2.0 * diff * inv_b;
                }
            }
        }
        let (vo, ret) = match vnorm {
            Some((m, s)) => ((buf.values[i] - m) / s, (buf.returns[i] - m) / s),
            None => (buf.values[i], buf.returns[i]),
        };
        let vc = vo + (v[r] - vo).clamp(-eps, eps);
        let (e1, e2) = ((v[r] - ret).powi(2), (vc - ret).powi(2));
        out.value += if cfg.clip_value { e1.max(e2) } else { e1 } as f64;
        let g = if !cfg.clip_value || e1 >= e2 {
            2.0 * (v[r] - ret)
        } else if (v[r] - vo).abs() < eps {
            2.0 * (vc - ret)
        } else {
            0.0
        };
        dv.row_mut(r)[0] = cfg.value_coef * g * inv_b;
    }
    for (g, d) in ac.log_std.grad.as_mut_slice().iter_mut().zip(&dlog_std) {
        *g += d - cfg.entropy_coef;
    }
    both(
        par,
        &mut ac.actor,
        &mut ac.critic,
        |actor, p| actor.backward_params(&dmu, p),
        |critic, p| critic.backward_params(&dv, p),
    );
    out.policy /= b as f64;
    out.value /= b as f64;
    out.bounds /= b as f64;
    out.smoothness /= b as f64;
    out.kl /= b as f64;
    let entropy: f64 = log_std
        .iter()
        .map(|&l| l as f64 + 0.5 + super::LN_SQRT_2PI as f64)
        .sum();
    out.total = out.policy + cfg.value_coef as f64 * out.value - cfg.entropy_coef as f64 * entropy
        + cfg.bounds_loss_coef as f64 * out.bounds
        + cfg.smoothness_coef as f64 * out.smoothness;
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A one-step bandit: reward = −‖a − a*‖². PPO on it must move the mean action towards a*.
    #[test]
    fn ppo_moves_the_mean_toward_the_rewarded_action() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let cfg = PpoConfig {
            num_envs: 64,
            rollout_steps: 4,
            hidden: vec![16],
            learning_rate: 3e-3,
            desired_kl: 0.0,
            ..Default::default()
        };
        let (od, ad) = (3, 2);
        let target = [0.5f32, -0.3];
        let mut ac = ActorCritic::new(od, ad, &cfg, &mut rng);
        let mut adam = Adam::new(cfg.learning_rate);
        let x = Tensor::from_vec(1, od, vec![0.2, -0.1, 0.4]);
        let dist = |ac: &mut ActorCritic| {
            let m = ac.mean(&x, Par::Seq);
            m.as_slice()
                .iter()
                .zip(target)
                .map(|(a, t)| (a - t).powi(2))
                .sum::<f32>()
        };
        let before = dist(&mut ac);
        for _ in 0..40 {
            let n = cfg.num_envs * cfg.rollout_steps;
            let mut buf = RolloutBuffer::new(cfg.rollout_steps, cfg.num_envs, od, ad);
            let xs = Tensor::from_fn(n, od, |_, c| x.get(0, c));
            let mu = ac.mean(&xs, Par::Seq);
            let v = ac.value(&xs, Par::Seq);
            let (a, lp) = ac.sample(&mu, &mut rng);
            buf.obs = xs.as_slice().to_vec();
            buf.actions = a.as_slice().to_vec();
            buf.mean = mu.as_slice().to_vec();
            buf.log_std = ac.log_std.value.as_slice().to_vec();
            buf.log_prob = lp;
            buf.values = v;
            buf.rewards = (0..n)
                .map(|r| {
                    -a.row(r)
                        .iter()
                        .zip(target)
                        .map(|(a, t)| (a - t).powi(2))
                        .sum::<f32>()
                })
                .collect();
            buf.dones = vec![true; n];
            buf.last_values = vec![0.0; cfg.num_envs];
            ppo_update(&mut ac, &mut adam, &mut buf, &cfg, &mut rng, Par::Seq).unwrap();
        }
        let after = dist(&mut ac);
        assert!(after < 0.2 * before, "‖μ − a*‖²: {before} → {after}");
    }

    /// The hand-written gradient of the whole PPO loss (clipped surrogate, clipped value loss, entropy)
    /// matches central finite differences, for parameters of the actor, the critic and `log σ`.
    #[test]
    fn ppo_loss_gradient_matches_finite_differences() {
        check_ppo_gradient(true);
    }

    /// The same with the released code's unclipped value loss, whose value differs from the clipped
    /// one on this batch.
    #[test]
    fn ppo_loss_gradient_without_value_clipping_matches_finite_differences() {
        let value = |clip_value| {
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let cfg = PpoConfig {
                hidden: vec![6],
                clip_value,
                ..Default::default()
            };
            let (od, ad, n) = (4, 3, 12);
            let mut ac = ActorCritic::new(od, ad, &cfg, &mut rng);
            let mut buf = RolloutBuffer::new(1, n, od, ad);
            buf.obs = (0..n * od).map(|i| (i as f32 * 0.37).sin()).collect();
            buf.actions = vec![0.1; n * ad];
            buf.mean = vec![0.0; n * ad];
            buf.log_std = vec![0.0; ad];
            buf.log_prob = vec![0.0; n];
            buf.values = (0..n).map(|i| 3.0 * (i as f32).cos()).collect();
            buf.returns = (0..n).map(|i| (i as f32 * 0.5).sin()).collect();
            buf.advantages = vec![0.0; n];
            let batch: Vec<usize> = (0..n).collect();
            minibatch_loss_and_grad(&mut ac, &buf, &batch, &cfg, Par::Seq).value
        };
        assert!(
            value(true) > value(false),
            "{} vs {}",
            value(true),
            value(false)
        );
        check_ppo_gradient(false);
    }

    /// With value normalisation the critic is fitted in the returns' normalised units: the loss
    /// gradient still matches finite differences, and the value term equals the plain one computed
    /// by hand from `(R − m) / s`.
    #[test]
    fn ppo_loss_gradient_with_value_normalisation_matches_finite_differences() {
        check_ppo_gradient_with(true, true);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cfg = PpoConfig {
            hidden: vec![5],
            clip_value: false,
            normalize_value: true,
            ..Default::default()
        };
        let (od, ad, n) = (3, 2, 8);
        let mut ac = ActorCritic::new(od, ad, &cfg, &mut rng);
        let returns: Vec<f32> = (0..n).map(|i| 20.0 + 5.0 * (i as f32).sin()).collect();
        ac.value_norm.as_mut().unwrap().update(&returns);
        let (m, s) = ac.value_affine();
        assert!((m - 20.0).abs() < 3.0 && s > 1.0, "m {m} s {s}");
        let mut buf = RolloutBuffer::new(1, n, od, ad);
        buf.obs = (0..n * od).map(|i| (i as f32 * 0.3).cos()).collect();
        buf.actions = vec![0.0; n * ad];
        buf.mean = vec![0.0; n * ad];
        buf.log_std = vec![0.0; ad];
        buf.log_prob = vec![0.0; n];
        buf.values = returns.clone();
        buf.returns = returns.clone();
        buf.advantages = vec![0.0; n];
        let batch: Vec<usize> = (0..n).collect();
        let x = gather(&buf, &batch);
        let raw = ac.critic.forward(&x, Par::Seq).as_slice().to_vec();
        // `value()` is in reward units: m + s · critic(x).
        let v = ac.value(&x, Par::Seq);
        for (v, r) in v.iter().zip(&raw) {
            assert_eq!(*v, m + s * r);
        }
        let expect: f64 = raw
            .iter()
            .zip(&returns)
            .map(|(c, r)| ((c - (r - m) / s) as f64).powi(2))
            .sum::<f64>()
            / n as f64;
        let got = minibatch_loss_and_grad(&mut ac, &buf, &batch, &cfg, Par::Seq).value;
        assert!((got - expect).abs() < 1e-6 * expect, "{got} vs {expect}");
    }

    fn check_ppo_gradient(clip_value: bool) {
        check_ppo_gradient_with(clip_value, false);
    }

    fn check_ppo_gradient_with(clip_value: bool, normalize_value: bool) {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let cfg = PpoConfig {
            hidden: vec![6],
            entropy_coef: 0.01,
            clip_range: 0.2,
            clip_value,
            normalize_value,
            // A tight action range, so that some means lie beyond it and the bounds loss is checked.
            clip_actions: 0.05,
            bounds_loss_coef: 0.5,
            smoothness_coef: 0.3,
            ..Default::default()
        };
        let (od, ad, n) = (4, 3, 12);
        let mut ac = ActorCritic::new(od, ad, &cfg, &mut rng);
        if let Some(vn) = ac.value_norm.as_mut() {
            vn.update(&[4.0, 6.0, 9.0, 3.0]);
        }
        // Move the policy away from the one that "collected", so some ratios are clipped.
        ac.visit_params_mut("", &mut |_, p| {
            for v in p.value.as_mut_slice() {
                *v += 0.3 * (crate::nn::normal(&mut rng) as f32);
            }
        });
        // 3 steps × 4 envs; env 1's episode ends after step 0, so its steps 0 and 1 are no
        // neighbours of the smoothness loss.
        let mut buf = RolloutBuffer::new(3, 4, od, ad);
        buf.dones = (0..n).map(|i| i == 1).collect();
        let r = |rng: &mut ChaCha8Rng| crate::nn::normal(rng) as f32;
        buf.obs = (0..n * od).map(|_| r(&mut rng)).collect();
        buf.actions = (0..n * ad).map(|_| r(&mut rng)).collect();
        buf.mean = (0..n * ad).map(|_| 0.3 * r(&mut rng)).collect();
        buf.log_std = vec![-0.2; ad];
        buf.log_prob = (0..n)
            .map(|i| {
                gaussian_log_prob(
                    &buf.actions[i * ad..(i + 1) * ad],
                    &buf.mean[i * ad..(i + 1) * ad],
                    &buf.log_std,
                )
            })
            .collect();
        buf.values = (0..n).map(|_| r(&mut rng)).collect();
        buf.returns = (0..n).map(|_| r(&mut rng)).collect();
        buf.advantages = (0..n).map(|_| r(&mut rng)).collect();
        let batch: Vec<usize> = (0..n).collect();
        let base = minibatch_loss_and_grad(&mut ac, &buf, &batch, &cfg, Par::Seq);
        assert!(
            base.clipped > 0 && base.clipped < n,
            "clipped {}",
            base.clipped
        );
        assert!(base.bounds > 0.0, "no mean beyond the action range");
        assert!(base.smoothness > 0.0, "no smoothness loss");
        let mut grads: Vec<(String, Vec<f32>)> = Vec::new();
        ac.visit_params("", &mut |name, p| {
            grads.push((name.into(), p.grad.as_slice().to_vec()))
        });
        let h = 1e-3f32;
        let mut checked = 0;
        for (name, g) in &grads {
            for k in 0..g.len().min(6) {
                let loss_at = |delta: f32| {
                    let mut probe = ac.clone();
                    probe.visit_params_mut("", &mut |n2, p| {
                        if n2 == name {
                            p.value.as_mut_slice()[k] += delta;
                        }
                    });
                    minibatch_loss_and_grad(&mut probe, &buf, &batch, &cfg, Par::Seq).total
                };
                let fd = (loss_at(h) - loss_at(-h)) / (2.0 * h as f64);
                let err = (fd - g[k] as f64).abs();
                assert!(
                    err < 2e-3 + 2e-2 * fd.abs(),
                    "{name}[{k}]: analytic {} vs numeric {fd}",
                    g[k]
                );
                checked += 1;
            }
        }
        assert!(checked > 20);
    }

    /// A whole update on two threads leaves every parameter and statistic bit-identical to the
    /// sequential update.
    #[test]
    fn update_on_two_threads_is_bit_identical_to_one() {
        let run = |par: Par| {
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let cfg = PpoConfig {
                num_envs: 16,
                rollout_steps: 4,
                hidden: vec![32, 16],
                ..Default::default()
            };
            let (od, ad, n) = (5, 3, 64);
            let mut ac = ActorCritic::new(od, ad, &cfg, &mut rng);
            let mut adam = Adam::new(cfg.learning_rate);
            let mut buf = RolloutBuffer::new(cfg.rollout_steps, cfg.num_envs, od, ad);
            let r = |rng: &mut ChaCha8Rng| crate::nn::normal(rng) as f32;
            buf.obs = (0..n * od).map(|_| r(&mut rng)).collect();
            let x = Tensor::from_vec(n, od, buf.obs.clone());
            let mu = ac.mean(&x, par);
            let v = ac.value(&x, par);
            let (a, lp) = ac.sample(&mu, &mut rng);
            buf.actions = a.as_slice().to_vec();
            buf.mean = mu.as_slice().to_vec();
            buf.log_std = ac.log_std.value.as_slice().to_vec();
            buf.log_prob = lp;
            buf.values = v;
            buf.rewards = (0..n).map(|_| r(&mut rng)).collect();
            buf.dones = (0..n).map(|i| i % 7 == 0).collect();
            buf.last_values = vec![0.0; cfg.num_envs];
            let stats = ppo_update(&mut ac, &mut adam, &mut buf, &cfg, &mut rng, par).unwrap();
            let mut bits = Vec::new();
            ac.visit_params("", &mut |_, p| {
                bits.extend(p.value.as_slice().iter().map(|v| v.to_bits()))
            });
            (bits, stats)
        };
        let seq = run(Par::Seq);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let two = pool.install(|| run(Par::rayon(2)));
        assert!(seq.0 == two.0, "parameters differ between 1 and 2 threads");
        assert_eq!(seq.1, two.1);
    }

    #[test]
    fn permutation_is_a_permutation() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut p = permutation(100, &mut rng);
        assert_ne!(p, (0..100).collect::<Vec<_>>());
        p.sort();
        assert_eq!(p, (0..100).collect::<Vec<_>>());
    }
}
