//! Generalised advantage estimation (Schulman et al. 2016), as used by PPO.

use crate::error::{Result, TrainError};

/// Computes advantages and returns for a rollout of `T` steps × `N` envs, stored
/// step-major (`index = t * N + env`).
///
/// `δ_t = r_t + γ (1 − done_t) V(s_{t+1}) − V(s_t)`,
/// `A_t = δ_t + γ λ (1 − done_t) A_{t+1}`, `R_t = A_t + V(s_t)`,
/// where `done_t` marks that the episode ended *after* step `t` (so `s_{t+1}` is a
/// reset state and is not bootstrapped) and `last_values` is `V(s_T)`.
/// Truncated episodes that should bootstrap can add `γ V(s_final)` to their reward.
#[allow(clippy::too_many_arguments)]
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    n_envs: usize,
    gamma: f32,
    lambda: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) -> Result<()> {
    let len = rewards.len();
    if n_envs == 0
        || !len.is_multiple_of(n_envs)
        || [values.len(), dones.len(), advantages.len(), returns.len()]
            .iter()
            .any(|&l| l != len)
        || last_values.len() != n_envs
    {
        return Err(TrainError::Shape {
            what: "gae",
            message: format!(
                "expected T×N = {len} entries in every buffer and N = {n_envs} last values"
            ),
        });
    }
    let steps = len / n_envs;
    for (e, &last) in last_values.iter().enumerate() {
        let mut next_adv = 0.0f32;
        let mut next_value = last;
        for t in (0..steps).rev() {
            let i = t * n_envs + e;
            let live = if dones[i] { 0.0 } else { 1.0 };
            let delta = rewards[i] + gamma * live * next_value - values[i];
            next_adv = delta + gamma * lambda * live * next_adv;
            advantages[i] = next_adv;
            returns[i] = next_adv + values[i];
            next_value = values[i];
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An env that pays reward 1 every step and ends after `k` steps has the exact
    /// value V(s_j) = (1 − γ^{k−j}) / (1 − γ) at step j of the episode. With exact
    /// values every TD error is zero, so GAE must return zero advantages and the
    /// returns must equal the values, for any λ.
    #[test]
    fn exact_values_give_zero_advantages_on_a_known_chain() {
        let (gamma, k, steps, n) = (0.96f32, 5usize, 12usize, 2usize);
        let v = |j: usize| (1.0 - gamma.powi((k - j) as i32)) / (1.0 - gamma);
        let mut rewards = vec![0.0; steps * n];
        let mut values = vec![0.0; steps * n];
        let mut dones = vec![false; steps * n];
        for t in 0..steps {
            for e in 0..n {
                let j = (t + 2 * e) % k; // the envs are out of phase
                rewards[t * n + e] = 1.0;
                values[t * n + e] = v(j);
                dones[t * n + e] = j == k - 1;
            }
        }
        let last: Vec<f32> = (0..n).map(|e| v((steps + 2 * e) % k)).collect();
        for lambda in [0.0, 0.5, 0.95, 1.0] {
            let (mut a, mut r) = (vec![0.0; steps * n], vec![0.0; steps * n]);
            gae(
                &rewards, &values, &dones, &last, n, gamma, lambda, &mut a, &mut r,
            )
            .unwrap();
            for i in 0..steps * n {
                assert!(a[i].abs() < 1e-4, "λ={lambda} i={i} A={}", a[i]);
                assert!((r[i] - values[i]).abs() < 1e-4);
            }
        }
    }

    /// With zero values and no termination, A_t = Σ_{i<T−t} (γλ)^i r, a geometric sum.
    #[test]
    fn zero_values_give_the_geometric_sum() {
        let (gamma, lambda, steps) = (0.96f32, 0.95f32, 8usize);
        let rewards = vec![2.0; steps];
        let (mut a, mut r) = (vec![0.0; steps], vec![0.0; steps]);
        gae(
            &rewards,
            &[0.0; 8],
            &[false; 8],
            &[0.0],
            1,
            gamma,
            lambda,
            &mut a,
            &mut r,
        )
        .unwrap();
        let x = gamma * lambda;
        for (t, at) in a.iter().enumerate() {
            let want = 2.0 * (1.0 - x.powi((steps - t) as i32)) / (1.0 - x);
            assert!((at - want).abs() < 1e-4, "t={t}: {at} vs {want}");
        }
        assert_eq!(a, r);
    }

    #[test]
    fn mismatched_buffers_are_an_error() {
        let (mut a, mut r) = (vec![0.0; 4], vec![0.0; 4]);
        assert!(gae(
            &[0.0; 4],
            &[0.0; 3],
            &[false; 4],
            &[0.0; 2],
            2,
            0.9,
            0.9,
            &mut a,
            &mut r
        )
        .is_err());
    }
}
