//! The Adam optimiser with global-norm gradient clipping.

use super::chunks::{pool_par, splits, CHUNK};
use super::wide::widened;
use super::{Parameters, Tensor};
use rayon::prelude::*;

/// Adam (Kingma & Ba 2015, Algorithm 1) in the form PyTorch's `torch.optim.Adam` computes it, preceded by
/// `clip_grad_norm_`-style clipping of the global gradient norm.
///
/// For every parameter `θ` with gradient `g`, at step `t = 1, 2, …`:
/// `m ← β₁m + (1 − β₁)g`, `v ← β₂v + (1 − β₂)g²`,
/// `θ ← θ − (lr / (1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + ε)`.
///
/// Clipping: `‖g‖ = √(Σ g²)` over all parameters (summed in `f64` in visiting order, then element order);
/// if `max_grad_norm` is set and `‖g‖` exceeds it, every gradient is scaled in place by
/// `max_grad_norm / (‖g‖ + 1e-6)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    /// Learning rate; PPO's KL-adaptive schedule changes it between updates.
    pub lr: f32,
    /// `β₁` (0.9). Kept in `f64`, like PyTorch's Python floats, so `1 − β` and `1 − βᵗ` carry no `f32`
    /// rounding of `β` (which would be 1.3e-5 relative for `1 − 0.999`).
    pub beta1: f64,
    /// `β₂` (0.999), in `f64` like `beta1`.
    pub beta2: f64,
    /// `ε` (1e-8).
    pub eps: f32,
    /// Global gradient-norm limit (1.0 for PPO); `None` disables clipping.
    pub max_grad_norm: Option<f32>,
    /// Decoupled weight decay λ (AdamW, Loshchilov & Hutter 2019, as `torch.optim.AdamW`: every value
    /// is first scaled by `1 − lr·λ`). 0 (plain Adam) unless set.
    pub weight_decay: f32,
    pub(crate) step: u64,
    /// First and second moments, one pair per parameter in visiting order, with the parameter's name.
    pub(crate) state: Vec<(String, Tensor, Tensor)>,
}

impl Adam {
    /// Adam with learning rate `lr`, `β₁ = 0.9`, `β₂ = 0.999`, `ε = 1e-8` and `max_grad_norm = 1.0`.
    pub fn new(lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            max_grad_norm: Some(1.0),
            weight_decay: 0.0,
            step: 0,
            state: Vec::new(),
        }
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// The moments `(m, v)` of the parameter called `name`, once a step has created them.
    pub fn moments(&self, name: &str) -> Option<(&Tensor, &Tensor)> {
        self.state
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, m, v)| (m, v))
    }

    /// Clips the gradients of `params` and applies one Adam update to their values. Returns the global
    /// gradient norm before clipping (PPO logs it).
    ///
    /// # Panics
    /// If `params` has different parameter names or shapes from the ones the first step saw.
    pub fn step(&mut self, params: &mut dyn Parameters) -> f32 {
        let mut sq = 0.0f64;
        params.visit_params("", &mut |_, p| {
            sq += p
                .grad
                .as_slice()
                .iter()
                .map(|g| *g as f64 * *g as f64)
                .sum::<f64>();
        });
        let norm = sq.sqrt() as f32;
        if let Some(max) = self.max_grad_norm {
            if norm > max {
                let coef = max / (norm + 1e-6);
                params.visit_params_mut("", &mut |_, p| {
                    p.grad.as_mut_slice().iter_mut().for_each(|g| *g *= coef)
                });
            }
        }
        if self.step == 0 && self.state.is_empty() {
            params.visit_params("", &mut |name, p| {
                let [r, c] = p.value.shape();
                self.state
                    .push((name.to_string(), Tensor::zeros(r, c), Tensor::zeros(r, c)));
            });
        }
        self.step += 1;
        let t = self.step as i32;
        let bias1 = 1.0 - self.beta1.powi(t);
        let bias2 = 1.0 - self.beta2.powi(t);
        let step_size = (self.lr as f64 / bias1) as f32;
        let bias2_sqrt = bias2.sqrt() as f32;
        let k = Moments {
            b1: self.beta1 as f32,
            b2: self.beta2 as f32,
            c1: (1.0 - self.beta1) as f32,
            c2: (1.0 - self.beta2) as f32,
            eps: self.eps,
            step_size,
            bias2_sqrt,
            decay: 1.0 - self.lr * self.weight_decay,
        };
        let par = pool_par();
        let mut index = 0;
        let state = &mut self.state;
        params.visit_params_mut("", &mut |name, p| {
            let (sname, m, v) = state
                .get_mut(index)
                .unwrap_or_else(|| panic!("Adam: unexpected parameter {name}"));
            assert!(
                sname == name && m.shape() == p.value.shape(),
                "Adam: parameter {name} differs from the first step's {sname}"
            );
            index += 1;
            let (m, v) = (m.as_mut_slice(), v.as_mut_slice());
            let (theta, grad) = (p.value.as_mut_slice(), p.grad.as_slice());
            if splits(par, theta.len()) {
                theta
                    .par_chunks_mut(CHUNK)
                    .zip(grad.par_chunks(CHUNK))
                    .zip(m.par_chunks_mut(CHUNK))
                    .zip(v.par_chunks_mut(CHUNK))
                    .for_each(|(((t, g), m), v)| adam_update(&k, t, g, m, v));
            } else {
                adam_update(&k, theta, grad, m, v);
            }
        });
        assert_eq!(
            index,
            state.len(),
            "Adam: the network has fewer parameters than at the first step"
        );
        norm
    }
}

/// The `f32` coefficients of one Adam step, shared by every parameter.
struct Moments {
    b1: f32,
    b2: f32,
    c1: f32,
    c2: f32,
    eps: f32,
    step_size: f32,
    bias2_sqrt: f32,
    decay: f32,
}

widened! {
    /// The update of [`Adam`]'s doc on matching runs of values, gradients and moments with the
    /// coefficients `k`. Element by element (so any split of the slices, and any vector width,
    /// gives the same bits); the decay multiplies by exactly 1 without weight decay.
    fn adam_update / adam_update_base(k: &Moments, theta: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) {
        for (((theta, &g), m), v) in theta.iter_mut().zip(grad).zip(m).zip(v) {
            *theta *= k.decay;
            *m = k.b1 * *m + k.c1 * g;
            *v = k.b2 * *v + k.c2 * g * g;
            let denom = v.sqrt() / k.bias2_sqrt + k.eps;
            *theta -= k.step_size * *m / denom;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Layer, Linear, Par, Param};

    /// One `[1, 2]` parameter.
    struct Two(Param);
    impl Parameters for Two {
        fn visit_params(&self, _: &str, f: &mut dyn FnMut(&str, &Param)) {
            f("p", &self.0);
        }
        fn visit_params_mut(&mut self, _: &str, f: &mut dyn FnMut(&str, &mut Param)) {
            f("p", &mut self.0);
        }
    }

    fn two(value: [f32; 2]) -> Two {
        Two(Param::new(Tensor::from_vec(1, 2, value.to_vec())))
    }

    #[test]
    fn adam_two_steps_match_hand_computation() {
        let mut p = two([1.0, -2.0]);
        let mut adam = Adam::new(0.1);
        // Step 1, g = [0.5, 0.1] (norm 0.51 < 1: no clipping).
        //   m = 0.1·g = [0.05, 0.01]; v = 0.001·g² = [2.5e-4, 1e-5]
        //   bias corrections 1 − 0.9 = 0.1 and 1 − 0.999 = 0.001, so m̂ = [0.5, 0.1], v̂ = [0.25, 0.01]
        //   θ −= 0.1 · m̂ / (√v̂ + 1e-8) = 0.1·[1 − 2e-8, 1 − 1e-7]  →  θ = [0.9, −2.1]
        p.0.grad = Tensor::from_vec(1, 2, vec![0.5, 0.1]);
        let norm = adam.step(&mut p);
        assert!((norm - 0.26f32.sqrt()).abs() < 1e-7);
        let want1 = [0.9f32, -2.1];
        for (a, b) in p.0.value.as_slice().iter().zip(want1) {
            assert!((a - b).abs() < 1e-6, "step 1: {a} vs {b}");
        }
        // Step 2, g = [−0.5, 0.3]:
        //   m = 0.9·[0.05, 0.01] + 0.1·[−0.5, 0.3] = [−0.005, 0.039]
        //   v = 0.999·[2.5e-4, 1e-5] + 0.001·[0.25, 0.09] = [4.9975e-4, 9.999e-5]
        //   1 − 0.9² = 0.19, 1 − 0.999² = 0.001999
        //   m̂ = [−0.02631579, 0.20526316], √v̂ = √[0.25000, 0.05002001] = [0.5, 0.22365154]
        //   θ −= 0.1·m̂/√v̂ = [−0.00526316, 0.09177811]  →  θ = [0.90526316, −2.19177811]
        p.0.grad = Tensor::from_vec(1, 2, vec![-0.5, 0.3]);
        adam.step(&mut p);
        let want2 = [0.905_263_2_f32, -2.191_778];
        for (a, b) in p.0.value.as_slice().iter().zip(want2) {
            assert!((a - b).abs() < 2e-6, "step 2: {a} vs {b}");
        }
        let (m, v) = adam.moments("p").unwrap();
        // f32 arithmetic: compare to 1e-6 relative.
        let rel = |a: f32, b: f64| ((a as f64 - b) / b).abs() < 1e-6;
        assert!(
            rel(m.get(0, 0), -0.005) && rel(m.get(0, 1), 0.039),
            "m = {m:?}"
        );
        assert!(
            rel(v.get(0, 0), 4.9975e-4) && rel(v.get(0, 1), 9.999e-5),
            "v = {v:?}"
        );
    }

    /// The update at the CPU's vector width keeps the baseline build's bits, on odd lengths and
    /// with weight decay, over values that exercise rounding (tiny, huge, negative, zero).
    #[test]
    fn widened_update_has_the_baseline_bits() {
        let k = Moments {
            b1: 0.9,
            b2: 0.999,
            c1: 0.1,
            c2: 0.001,
            eps: 1e-8,
            step_size: 3e-4,
            bias2_sqrt: 0.0447,
            decay: 0.9999,
        };
        let n = 1_037;
        let f = |i: usize, s: f32| (i as f32 * s).sin() * 10f32.powi((i % 9) as i32 - 4);
        let (theta, grad, m, v): (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) = (
            (0..n).map(|i| f(i, 0.37)).collect(),
            (0..n)
                .map(|i| if i % 17 == 0 { 0.0 } else { f(i, 1.3) })
                .collect(),
            (0..n).map(|i| f(i, 0.11)).collect(),
            (0..n).map(|i| f(i, 0.53).abs()).collect(),
        );
        let (mut t1, mut m1, mut v1) = (theta.clone(), m.clone(), v.clone());
        let (mut t2, mut m2, mut v2) = (theta, m, v);
        adam_update(&k, &mut t1, &grad, &mut m1, &mut v1);
        adam_update_base(&k, &mut t2, &grad, &mut m2, &mut v2);
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&t1),
            bits(&t2),
            "values ({:?})",
            crate::nn::wide::level()
        );
        assert_eq!(bits(&m1), bits(&m2));
        assert_eq!(bits(&v1), bits(&v2));
    }

    /// AdamW: with a zero gradient the Adam step is 0 and only the decay acts, `θ·(1 − lr·λ)`.
    #[test]
    fn adamw_decays_the_values_before_the_adam_step() {
        let mut p = two([2.0, -1.0]);
        let mut adam = Adam {
            weight_decay: 0.5,
            ..Adam::new(0.1)
        };
        adam.step(&mut p);
        assert_eq!(p.0.value.as_slice(), &[2.0 * 0.95, -0.95]);
    }

    #[test]
    fn adam_clips_the_global_gradient_norm() {
        // g = [3, 4]: ‖g‖ = 5 > 1, so g becomes [3, 4]·1/(5 + 1e-6) = [0.6, 0.8] (to 1e-7), and the first
        // moment is 0.1 of that.
        let mut p = two([0.0, 0.0]);
        p.0.grad = Tensor::from_vec(1, 2, vec![3.0, 4.0]);
        let mut adam = Adam::new(1e-3);
        assert_eq!(adam.step(&mut p), 5.0);
        assert!((p.0.grad.get(0, 0) - 0.6).abs() < 1e-6 && (p.0.grad.get(0, 1) - 0.8).abs() < 1e-6);
        let (m, _) = adam.moments("p").unwrap();
        assert!((m.get(0, 0) - 0.06).abs() < 1e-7 && (m.get(0, 1) - 0.08).abs() < 1e-7);
        // Without clipping the same gradient is used as is.
        let mut q = two([0.0, 0.0]);
        q.0.grad = Tensor::from_vec(1, 2, vec![3.0, 4.0]);
        let mut plain = Adam {
            max_grad_norm: None,
            ..Adam::new(1e-3)
        };
        plain.step(&mut q);
        assert_eq!(q.0.grad.as_slice(), &[3.0, 4.0]);
    }

    #[test]
    fn adam_reduces_a_linear_regression_loss() {
        // Fit y = 2x − 1 with a 1 → 1 Linear layer.
        let mut lin = Linear::from_weights(
            Tensor::from_vec(1, 1, vec![0.0]),
            Tensor::from_vec(1, 1, vec![0.0]),
        );
        let x = Tensor::from_fn(8, 1, |r, _| r as f32 / 4.0 - 1.0);
        let target: Vec<f32> = x.as_slice().iter().map(|x| 2.0 * x - 1.0).collect();
        let mut adam = Adam::new(0.05);
        let mut loss = f32::INFINITY;
        for _ in 0..400 {
            let y = lin.forward(&x, Par::Seq).clone();
            loss = y
                .as_slice()
                .iter()
                .zip(&target)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f32>()
                / 8.0;
            let dy = Tensor::from_fn(8, 1, |r, _| 2.0 * (y.get(r, 0) - target[r]) / 8.0);
            lin.zero_grad();
            lin.backward(&dy, Par::Seq);
            adam.step(&mut lin);
        }
        assert!(loss < 1e-4, "loss {loss}");
        assert!((lin.weight.value.get(0, 0) - 2.0).abs() < 1e-2);
    }
}
