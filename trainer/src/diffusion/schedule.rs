//! The DDPM noise schedule: squared-cosine ᾱ, the forward noising and one reverse step.

use crate::{Result, TrainError};

/// Offset `s` of the squared-cosine schedule (Nichol & Dhariwal 2021, eq. 17).
pub const COSINE_OFFSET: f64 = 0.008;
/// Cap on every β (the same paper: avoids a singular last step).
pub const MAX_BETA: f64 = 0.999;

/// `f(u) = cos²(((u + s)/(1 + s))·π/2)` for `u ∈ [0, 1]`; `ᾱ(u) = f(u)/f(0)`.
fn cosine_alpha_bar(u: f64) -> f64 {
    let c = ((u + COSINE_OFFSET) / (1.0 + COSINE_OFFSET) * std::f64::consts::FRAC_PI_2).cos();
    c * c
}

/// The `K`-step schedule of a DDPM (Ho et al. 2020) with the squared-cosine ᾱ of Nichol & Dhariwal
/// (2021, eq. 17): `β_k = min(1 − ᾱ((k+1)/K)/ᾱ(k/K), 0.999)` and `ᾱ_k = Π_{i≤k} (1 − β_i)` for
/// `k = 0 … K−1` (step `k` of the forward process takes `x_{k−1}` to `x_k`, `x_{−1}` being the data),
/// computed in `f64`. This is the `squaredcos_cap_v2` schedule the Diffusion Policy code uses.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseSchedule {
    /// `β_k`.
    pub betas: Vec<f64>,
    /// `ᾱ_k`.
    pub alpha_bars: Vec<f64>,
    /// The denoiser's step `τ_k` of each step `k`: `k` itself for a training schedule, the kept
    /// steps for one made by [`NoiseSchedule::respaced`].
    pub denoiser_steps: Vec<usize>,
}

impl NoiseSchedule {
    /// The squared-cosine schedule over `steps` diffusion steps (≥ 1).
    pub fn squared_cosine(steps: usize) -> Result<Self> {
        if steps == 0 {
            return Err(TrainError::InvalidNetwork(
                "a diffusion schedule needs at least one step".into(),
            ));
        }
        let k = steps as f64;
        let betas: Vec<f64> = (0..steps)
            .map(|i| {
                let (u0, u1) = (i as f64 / k, (i + 1) as f64 / k);
                (1.0 - cosine_alpha_bar(u1) / cosine_alpha_bar(u0)).min(MAX_BETA)
            })
            .collect();
        let mut acc = 1.0;
        let alpha_bars = betas
            .iter()
            .map(|b| {
                acc *= 1.0 - b;
                acc
            })
            .collect();
        Ok(Self {
            betas,
            alpha_bars,
            denoiser_steps: (0..steps).collect(),
        })
    }

    /// The schedule of sampling with `steps` of the `K` steps (Nichol & Dhariwal 2021, sec. 4,
    /// "respacing"): the kept steps `τ_0 < … < τ_{S−1}` evenly spaced from 0 to `K − 1`
    /// (`τ_j = round(j·(K−1)/(S−1))`; `τ_0 = K − 1` alone for `S = 1`), `ᾱ'_j = ᾱ_{τ_j}` and
    /// `β'_j = 1 − ᾱ'_j/ᾱ'_{j−1}` (`ᾱ'_{−1} = 1`), so the DDPM reverse step of the new schedule
    /// jumps from `x_{τ_j}` to `x_{τ_{j−1}}`; the denoiser is asked for step `τ_j`. `steps = K` gives
    /// this schedule itself (the same bits).
    ///
    /// # Errors
    /// Unless `1 ≤ steps ≤ K`.
    pub fn respaced(&self, steps: usize) -> Result<Self> {
        let k = self.steps();
        if steps == 0 || steps > k {
            return Err(TrainError::InvalidNetwork(format!(
                "sampling with {steps} of the schedule's {k} steps: expected 1 to {k}"
            )));
        }
        if steps == k {
            return Ok(self.clone());
        }
        let taus: Vec<usize> = if steps == 1 {
            vec![k - 1]
        } else {
            (0..steps)
                .map(|j| ((j * (k - 1)) as f64 / (steps - 1) as f64).round() as usize)
                .collect()
        };
        let alpha_bars: Vec<f64> = taus.iter().map(|&t| self.alpha_bars[t]).collect();
        let betas = alpha_bars
            .iter()
            .enumerate()
            .map(|(j, &a)| 1.0 - a / if j == 0 { 1.0 } else { alpha_bars[j - 1] })
            .collect();
        Ok(Self {
            betas,
            alpha_bars,
            denoiser_steps: taus,
        })
    }

    /// Number of diffusion steps `K`.
    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// The forward process in one jump (Ho et al. 2020, eq. 4):
    /// `x_k = √ᾱ_k·x₀ + √(1 − ᾱ_k)·ε`, written into `out`.
    pub fn add_noise(&self, k: usize, x0: &[f32], eps: &[f32], out: &mut [f32]) {
        let (a, b) = (
            self.alpha_bars[k].sqrt() as f32,
            (1.0 - self.alpha_bars[k]).sqrt() as f32,
        );
        for ((o, x), e) in out.iter_mut().zip(x0).zip(eps) {
            *o = a * x + b * e;
        }
    }

    /// One reverse step from `x_k` given the predicted noise `ε̂`, in place (Ho et al. 2020, eqs. 6-7
    /// with the predicted `x̂₀` clipped to `[−clip, clip]`, variance `β̃_k`):
    /// `x̂₀ = (x_k − √(1−ᾱ_k)·ε̂)/√ᾱ_k`, `μ = √ᾱ_{k−1}β_k/(1−ᾱ_k)·x̂₀ + √α_k(1−ᾱ_{k−1})/(1−ᾱ_k)·x_k`,
    /// `x_{k−1} = μ + √β̃_k·z` with `β̃_k = (1−ᾱ_{k−1})/(1−ᾱ_k)·β_k` (`ᾱ_{−1} = 1`, so the last
    /// step `k = 0` adds no noise and `x₀ = x̂₀`). `z` is read only for `k > 0`.
    pub fn reverse_step(&self, k: usize, eps_hat: &[f32], z: &[f32], clip: f32, x: &mut [f32]) {
        let ab = self.alpha_bars[k];
        let ab_prev = if k == 0 { 1.0 } else { self.alpha_bars[k - 1] };
        let beta = self.betas[k];
        let c0 = (ab_prev.sqrt() * beta / (1.0 - ab)) as f32;
        let ck = ((1.0 - beta).sqrt() * (1.0 - ab_prev) / (1.0 - ab)) as f32;
        let sigma = ((1.0 - ab_prev) / (1.0 - ab) * beta).max(1e-20).sqrt() as f32;
        let (sa, sb) = (ab.sqrt() as f32, (1.0 - ab).sqrt() as f32);
        for (i, xi) in x.iter_mut().enumerate() {
            let x0 = ((*xi - sb * eps_hat[i]) / sa).clamp(-clip, clip);
            let mut next = c0 * x0 + ck * *xi;
            if k > 0 {
                next += sigma * z[i];
            }
            *xi = next;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uncapped, the product telescopes: `ᾱ_k = ᾱ((k+1)/K)/ᾱ(0)` exactly (up to `f64` rounding); the
    /// last β is capped at 0.999 (ᾱ(1) = 0, so the closed form there is 0).
    #[test]
    fn alpha_bar_matches_the_closed_form() {
        for steps in [1usize, 10, 100] {
            let s = NoiseSchedule::squared_cosine(steps).unwrap();
            for k in 0..steps {
                let closed =
                    cosine_alpha_bar((k + 1) as f64 / steps as f64) / cosine_alpha_bar(0.0);
                if s.betas[k] < MAX_BETA {
                    assert!(
                        (s.alpha_bars[k] - closed).abs() < 1e-12,
                        "K {steps} k {k}: {} vs {closed}",
                        s.alpha_bars[k]
                    );
                }
            }
            assert_eq!(s.betas[steps - 1], MAX_BETA);
            assert!(s.alpha_bars.windows(2).all(|w| w[1] < w[0]));
            assert!(s.alpha_bars[steps - 1] <= 1.0 - MAX_BETA + 1e-12);
        }
        // K = 10 by hand: ᾱ_0 = cos²(0.108/1.008·π/2)/cos²(0.008/1.008·π/2).
        let s = NoiseSchedule::squared_cosine(10).unwrap();
        let f = |u: f64| {
            ((u + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        assert!((s.alpha_bars[0] - f(0.1) / f(0.0)).abs() < 1e-12);
        assert!(
            (s.alpha_bars[0] - 0.972_09).abs() < 1e-5,
            "{}",
            s.alpha_bars[0]
        );
    }

    /// Respacing keeps evenly spaced steps with their ᾱ, whose β telescope back to them; all
    /// steps give the schedule itself; 0 steps or more than `K` are refused.
    #[test]
    fn a_respaced_schedule_keeps_evenly_spaced_steps_and_their_alpha_bars() {
        let s = NoiseSchedule::squared_cosine(10).unwrap();
        assert_eq!(s.denoiser_steps, (0..10).collect::<Vec<_>>());
        assert_eq!(s.respaced(10).unwrap(), s);
        let r = s.respaced(5).unwrap();
        assert_eq!(r.denoiser_steps, [0, 2, 5, 7, 9]);
        assert_eq!(r.steps(), 5);
        let mut acc = 1.0;
        for (j, &t) in r.denoiser_steps.iter().enumerate() {
            assert_eq!(r.alpha_bars[j], s.alpha_bars[t]);
            acc *= 1.0 - r.betas[j];
            assert!((acc - r.alpha_bars[j]).abs() < 1e-12, "step {j}");
            assert!(r.betas[j] > 0.0 && r.betas[j] <= 1.0);
        }
        assert_eq!(s.respaced(1).unwrap().denoiser_steps, [9]);
        assert_eq!(s.respaced(2).unwrap().denoiser_steps, [0, 9]);
        assert!(s.respaced(0).is_err() && s.respaced(11).is_err());
    }

    /// With the true noise, one reverse step from `x_k` recovers `x₀`'s posterior mean; at `k = 0` it
    /// returns `x₀` itself.
    #[test]
    fn reverse_step_with_the_true_noise_recovers_the_data_at_the_last_step() {
        let s = NoiseSchedule::squared_cosine(10).unwrap();
        let x0 = [0.3f32, -0.7, 0.9];
        let eps = [0.5f32, -1.2, 0.1];
        let mut x = [0.0f32; 3];
        s.add_noise(0, &x0, &eps, &mut x);
        s.reverse_step(0, &eps, &[0.0; 3], 1.0, &mut x);
        for (a, b) in x.iter().zip(x0) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert!(NoiseSchedule::squared_cosine(0).is_err());
    }
}
