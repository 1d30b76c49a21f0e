//! The DDPM policy: the ε-prediction loss, deterministic sampling, and the EMA of its weights.

use faer::Par;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::denoiser::Denoiser;
use super::schedule::NoiseSchedule;
use crate::nn::{normal, Parameters, Tensor};

/// The DDPM action sampler `π(A_t | O_t)` (UniDexFPM sec. IV-B, eqs. 9-10; Chi et al. 2023): the
/// denoiser and its noise schedule. Actions live in `[−1, 1]` (the env's clipped actions), which is
/// also the clip of every predicted `x̂₀`.
#[derive(Clone, Debug)]
pub struct DiffusionPolicy {
    /// `ε_θ`.
    pub denoiser: Denoiser,
    /// `β_k`, `ᾱ_k`.
    pub schedule: NoiseSchedule,
}

/// `N(0, 1)` samples into `out`, from `rng` in order.
fn gaussian(rng: &mut ChaCha8Rng, out: &mut [f32]) {
    for v in out.iter_mut() {
        *v = normal(rng) as f32;
    }
}

impl DiffusionPolicy {
    /// The ε-prediction loss of eq. 10, `L = mean ‖ε − ε_θ(√ᾱ_k·A⁰ + √(1−ᾱ_k)·ε, k, O)‖²`, for a batch
    /// of clean action sequences `actions: [B, T_p·A]` and (normalised) observation frames
    /// `obs: [B, T_o·O]`, with `k ~ U{0 … K−1}` and `ε ~ N(0, I)` drawn from `rng` (per sample: `k`,
    /// then its `ε` in order). Adds the gradient of `L` to every parameter and returns `L`.
    pub fn loss_and_backward(
        &mut self,
        actions: &Tensor,
        obs: &Tensor,
        rng: &mut ChaCha8Rng,
        par: Par,
    ) -> f64 {
        let [b, w] = actions.shape();
        let mut eps = Tensor::zeros(b, w);
        let mut noisy = Tensor::zeros(b, w);
        let mut steps = Vec::with_capacity(b);
        for r in 0..b {
            let k = rng.random_range(0..self.schedule.steps());
            steps.push(k);
            gaussian(rng, eps.row_mut(r));
            let (e, x0) = (eps.row(r).to_vec(), actions.row(r));
            self.schedule.add_noise(k, x0, &e, noisy.row_mut(r));
        }
        let pred = self.denoiser.forward(&noisy, obs, &steps, par);
        let n = (b * w) as f64;
        let mut loss = 0.0f64;
        let mut dpred = Tensor::zeros(b, w);
        for ((d, p), e) in dpred
            .as_mut_slice()
            .iter_mut()
            .zip(pred.as_slice())
            .zip(eps.as_slice())
        {
            let diff = p - e;
            loss += diff as f64 * diff as f64;
            *d = (2.0 * diff as f64 / n) as f32;
        }
        self.denoiser.backward(&dpred, par);
        loss / n
    }

    /// The same student sampling with `steps` of its `K` steps ([`NoiseSchedule::respaced`]; the
    /// denoiser unchanged).
    ///
    /// # Errors
    /// Unless `1 ≤ steps ≤ K`.
    pub fn respaced(&self, steps: usize) -> crate::Result<Self> {
        Ok(Self {
            denoiser: self.denoiser.clone(),
            schedule: self.schedule.respaced(steps)?,
        })
    }

    /// Samples action sequences `[B, T_p·A]` for the (normalised) observation frames `obs: [B, T_o·O]`
    /// by the `K`-step DDPM reverse process from `x_{K−1} ~ N(0, I)`: `K` denoiser passes, each followed
    /// by [`NoiseSchedule::reverse_step`] with `x̂₀` clipped to `[−1, 1]`. All noise comes from `rng`
    /// (the initial sample row by row, then each step's `z` row by row), so the same seed gives the
    /// same bits for any thread count.
    pub fn sample(&mut self, obs: &Tensor, rng: &mut ChaCha8Rng, par: Par) -> Tensor {
        self.sample_with_noise(obs, &mut |out| gaussian(rng, out), par)
    }

    /// [`DiffusionPolicy::sample`] with its `N(0, 1)` draws from `noise` (called with the whole
    /// initial sample `[B, T_p·A]` first, then once per step `k > 0` for its `z`), e.g. the runtime's
    /// `NoiseStream`, to compare this f32 student with the exported int8 one on the same noise.
    pub fn sample_with_noise(
        &mut self,
        obs: &Tensor,
        noise: &mut dyn FnMut(&mut [f32]),
        par: Par,
    ) -> Tensor {
        let b = obs.rows();
        let w = self.denoiser.config.horizon * self.denoiser.action_dim;
        let mut x = Tensor::zeros(b, w);
        noise(x.as_mut_slice());
        let mut z = Tensor::zeros(b, w);
        for k in (0..self.schedule.steps()).rev() {
            let t = self.schedule.denoiser_steps[k];
            let eps = self.denoiser.forward(&x, obs, &vec![t; b], par).clone();
            if k > 0 {
                noise(z.as_mut_slice());
            }
            for r in 0..b {
                self.schedule
                    .reverse_step(k, eps.row(r), z.row(r), 1.0, x.row_mut(r));
            }
        }
        x
    }
}

/// The EMA decay of Diffusion Policy's `EMAModel` at optimiser step `step` (0-based):
/// `1 − (1 + step)^(−3/4)`, at most `max_decay`.
pub fn ema_decay(step: u64, max_decay: f32) -> f32 {
    let d = 1.0 - (1.0 + step as f64).powf(-0.75);
    (d as f32).clamp(0.0, max_decay)
}

/// `θ_ema ← d·θ_ema + (1 − d)·θ` for every parameter (same names and shapes in the same order).
pub fn ema_update(ema: &mut dyn Parameters, live: &dyn Parameters, decay: f32) {
    let mut values: Vec<Vec<f32>> = Vec::new();
    live.visit_params("", &mut |_, p| values.push(p.value.as_slice().to_vec()));
    let mut i = 0;
    ema.visit_params_mut("", &mut |name, p| {
        let v = &values[i];
        assert_eq!(v.len(), p.value.as_slice().len(), "EMA: parameter {name}");
        for (e, x) in p.value.as_mut_slice().iter_mut().zip(v) {
            *e = decay * *e + (1.0 - decay) * x;
        }
        i += 1;
    });
}

#[cfg(test)]
mod tests {
    use super::super::denoiser::DenoiserConfig;
    use super::*;
    use crate::nn::Adam;
    use rand::SeedableRng;

    fn tiny() -> DiffusionPolicy {
        let cfg = DenoiserConfig {
            width: 16,
            layers: 1,
            heads: 2,
            obs_frames: 1,
            horizon: 2,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        DiffusionPolicy {
            denoiser: Denoiser::new(&cfg, 3, 2, &mut rng).unwrap(),
            schedule: NoiseSchedule::squared_cosine(10).unwrap(),
        }
    }

    /// A one-step denoise recovers a known ε: a tiny denoiser trained on a single (x₀, O) pair at a
    /// fixed step `k` learns to predict the ε that made `x_k`; the reverse step with that prediction
    /// then lands near x₀'s posterior mean, and at `k = 0` on x₀ itself.
    #[test]
    fn a_tiny_model_learns_to_recover_a_known_noise() {
        let mut p = tiny();
        let x0 = [0.5f32, -0.25, 0.75, 0.0];
        let eps = [0.8f32, -0.4, 0.3, -1.1];
        let obs = Tensor::from_vec(1, 3, vec![0.2, -0.1, 0.4]);
        let k = 0;
        let mut xk = [0.0f32; 4];
        p.schedule.add_noise(k, &x0, &eps, &mut xk);
        let noisy = Tensor::from_vec(1, 4, xk.to_vec());
        let mut adam = Adam::new(3e-3);
        let mut last = f64::INFINITY;
        for _ in 0..400 {
            p.denoiser.zero_grad();
            let pred = p.denoiser.forward(&noisy, &obs, &[k], Par::Seq).clone();
            let d: Vec<f32> = pred
                .as_slice()
                .iter()
                .zip(eps)
                .map(|(a, b)| 2.0 * (a - b) / 4.0)
                .collect();
            last = pred
                .as_slice()
                .iter()
                .zip(eps)
                .map(|(a, b)| ((a - b) as f64).powi(2))
                .sum::<f64>()
                / 4.0;
            p.denoiser.backward(&Tensor::from_vec(1, 4, d), Par::Seq);
            adam.step(&mut p.denoiser);
        }
        assert!(last < 1e-4, "ε loss after training: {last}");
        let pred = p.denoiser.forward(&noisy, &obs, &[k], Par::Seq).clone();
        let mut x = xk;
        p.schedule
            .reverse_step(k, pred.as_slice(), &[0.0; 4], 1.0, &mut x);
        for (a, b) in x.iter().zip(x0) {
            assert!((a - b).abs() < 0.01, "{a} vs {b}");
        }
    }

    /// The loss of `loss_and_backward` is the mean squared error of the prediction, and the training
    /// step lowers it on a fixed batch.
    #[test]
    fn the_epsilon_loss_falls_when_trained() {
        let mut p = tiny();
        let acts = Tensor::from_fn(8, 4, |r, c| ((r * 4 + c) as f32 * 0.37).sin());
        let obs = Tensor::from_fn(8, 3, |r, c| ((r + c) as f32 * 0.5).cos());
        let mut adam = Adam::new(1e-3);
        let mut first = None;
        let mut total = 0.0;
        for i in 0..300 {
            let mut rng = ChaCha8Rng::seed_from_u64(i % 4);
            p.denoiser.zero_grad();
            let l = p.loss_and_backward(&acts, &obs, &mut rng, Par::Seq);
            adam.step(&mut p.denoiser);
            if i < 4 {
                *first.get_or_insert(0.0) += l;
            }
            if i >= 296 {
                total += l;
            }
        }
        assert!(total < 0.5 * first.unwrap(), "{total} vs {first:?}");
    }

    #[test]
    fn sampling_is_bit_identical_across_thread_counts_and_in_range() {
        let mut p = tiny();
        let obs = Tensor::from_fn(5, 3, |r, c| (r as f32 - c as f32) * 0.3);
        let a = p.sample(&obs, &mut ChaCha8Rng::seed_from_u64(7), Par::Seq);
        let b = crate::train::with_threads(2, |par| {
            p.clone()
                .sample(&obs, &mut ChaCha8Rng::seed_from_u64(7), par)
        })
        .unwrap();
        assert_eq!(a.as_slice(), b.as_slice());
        assert!(a.as_slice().iter().all(|v| v.abs() <= 1.0 + 1e-6));
        let c = p.sample(&obs, &mut ChaCha8Rng::seed_from_u64(8), Par::Seq);
        assert_ne!(a.as_slice(), c.as_slice());
    }

    #[test]
    fn ema_follows_the_diffusion_policy_warm_up() {
        assert_eq!(ema_decay(0, 0.9999), 0.0);
        assert!((ema_decay(15, 0.9999) - (1.0 - 16f32.powf(-0.75))).abs() < 1e-6);
        assert_eq!(ema_decay(u64::MAX / 2, 0.9999), 0.9999);
        let mut ema = tiny().denoiser;
        let live = {
            let mut l = ema.clone();
            l.visit_params_mut("", &mut |_, p| {
                p.value.as_mut_slice().iter_mut().for_each(|v| *v += 1.0)
            });
            l
        };
        let before = ema.pos.value.get(0, 0);
        ema_update(&mut ema, &live, 0.75);
        assert!((ema.pos.value.get(0, 0) - (before + 0.25)).abs() < 1e-6);
    }
}
