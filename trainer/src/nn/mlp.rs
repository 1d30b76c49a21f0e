//! A stack of Linear layers with ELU between them.

use super::chunks::for_each_chunk;
use super::elu::{elu_backward_in_place, elu_in_place};
use super::param::join;
use super::{Init, Layer, Linear, Param, Parameters, Tensor};
use faer::Par;
use rand_chacha::ChaCha8Rng;

/// `h₀ = x`, `hᵢ₊₁ = ELU(hᵢ·Wᵢ + bᵢ)`, with no activation after the last layer unless
/// `activate_output` is set. Input `[batch, in]`, output `[batch, out]`.
///
/// The PPO actor and critic are `Mlp`s `obs → 1024, 1024, 512, 512 → out` (Table 5 of UniDexGrasp++).
/// Hidden layers are initialised orthogonally with gain `√2`, the output layer as `output_init` says.
#[derive(Clone, Debug)]
pub struct Mlp {
    /// The layers, input side first.
    pub layers: Vec<Linear>,
    /// `α` of every ELU.
    pub alpha: f32,
    /// Whether an ELU follows the last layer too (true for PointNet's shared per-point MLP).
    pub activate_output: bool,
    /// `acts[0]` is the input, `acts[i + 1]` the (activated) output of layer `i`.
    acts: Vec<Tensor>,
    grad: Tensor,
    grad_next: Tensor,
    dx: Tensor,
}

impl Mlp {
    /// An MLP `inputs → hidden[0] → … → outputs`.
    pub fn new(
        inputs: usize,
        hidden: &[usize],
        outputs: usize,
        output_init: Init,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let mut widths = vec![inputs];
        widths.extend_from_slice(hidden);
        widths.push(outputs);
        let last = widths.len() - 2;
        let layers = (0..=last)
            .map(|i| {
                let init = if i == last {
                    output_init
                } else {
                    Init::Orthogonal {
                        gain: std::f32::consts::SQRT_2,
                    }
                };
                Linear::new(widths[i], widths[i + 1], init, rng)
            })
            .collect();
        Self::from_layers(layers, false)
    }

    /// An MLP made of the given layers (each one's output width must equal the next one's input width).
    pub fn from_layers(layers: Vec<Linear>, activate_output: bool) -> Self {
        assert!(!layers.is_empty(), "Mlp: needs at least one layer");
        for w in layers.windows(2) {
            assert_eq!(
                w[0].outputs(),
                w[1].inputs(),
                "Mlp: layer widths do not chain"
            );
        }
        let acts = vec![Tensor::zeros(0, 0); layers.len() + 1];
        let z = Tensor::zeros(0, 0);
        Self {
            layers,
            alpha: 1.0,
            activate_output,
            acts,
            grad: z.clone(),
            grad_next: z.clone(),
            dx: z,
        }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs()
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs()
    }

    /// The output of the last forward pass.
    pub fn output(&self) -> &Tensor {
        &self.acts[self.layers.len()]
    }

    /// `∂L/∂x` from the last [`Layer::backward`] call (empty before the first one).
    pub fn input_grad(&self) -> &Tensor {
        &self.dx
    }

    /// Backward pass that accumulates all parameter gradients but skips `∂L/∂x` (one matmul fewer: the
    /// observation batch of PPO needs no gradient).
    pub fn backward_params(&mut self, dy: &Tensor, par: Par) {
        self.backward_impl(dy, false, par);
    }

    fn backward_impl(&mut self, dy: &Tensor, input_grad: bool, par: Par) {
        let n = self.layers.len();
        assert_eq!(
            dy.shape(),
            self.acts[n].shape(),
            "Mlp::backward: gradient shape differs from the output"
        );
        self.grad.clone_from(dy);
        if self.activate_output {
            elu_backward_in_place(
                self.grad.as_mut_slice(),
                self.acts[n].as_slice(),
                self.alpha,
            );
        }
        for i in (0..n).rev() {
            if i > 0 {
                self.layers[i].backward_from(
                    &self.acts[i],
                    &self.grad,
                    Some(&mut self.grad_next),
                    par,
                );
                elu_backward_in_place(
                    self.grad_next.as_mut_slice(),
                    self.acts[i].as_slice(),
                    self.alpha,
                );
                std::mem::swap(&mut self.grad, &mut self.grad_next);
            } else {
                let dx = if input_grad { Some(&mut self.dx) } else { None };
                self.layers[0].backward_from(&self.acts[0], &self.grad, dx, par);
            }
        }
    }
}

impl Parameters for Mlp {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        for (i, l) in self.layers.iter().enumerate() {
            l.visit_params(&join(prefix, &format!("layers.{i}")), f);
        }
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        for (i, l) in self.layers.iter_mut().enumerate() {
            l.visit_params_mut(&join(prefix, &format!("layers.{i}")), f);
        }
    }
}

impl Layer for Mlp {
    fn forward(&mut self, x: &Tensor, par: Par) -> &Tensor {
        let n = self.layers.len();
        self.acts[0].clone_from(x);
        for i in 0..n {
            let (done, rest) = self.acts.split_at_mut(i + 1);
            self.layers[i].apply(&done[i], &mut rest[0], par);
            if i + 1 < n || self.activate_output {
                let alpha = self.alpha;
                for_each_chunk(rest[0].as_mut_slice(), par, |c| elu_in_place(c, alpha));
            }
        }
        &self.acts[n]
    }

    fn backward(&mut self, dy: &Tensor, par: Par) -> &Tensor {
        self.backward_impl(dy, true, par);
        &self.dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{check_every_param_gets_gradient, check_layer};
    use rand::SeedableRng;

    #[test]
    fn mlp_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut mlp = Mlp::new(4, &[6, 5], 3, Init::Orthogonal { gain: 1.0 }, &mut rng);
        check_layer(&mut mlp, 3, 4, 41);
        check_every_param_gets_gradient(&mut mlp, 3, 4, 42);
        mlp.activate_output = true;
        check_layer(&mut mlp, 3, 4, 43);
    }

    #[test]
    fn mlp_backward_params_gives_the_same_parameter_gradients() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut a = Mlp::new(4, &[6], 3, Init::Uniform, &mut rng);
        let mut b = a.clone();
        let x = crate::nn::gradcheck::random(5, 4, &mut rng);
        let dy = crate::nn::gradcheck::random(5, 3, &mut rng);
        a.forward(&x, Par::Seq);
        a.backward(&dy, Par::Seq);
        b.forward(&x, Par::Seq);
        b.backward_params(&dy, Par::Seq);
        let (mut ga, mut gb) = (Vec::new(), Vec::new());
        a.visit_params("", &mut |_, p| ga.extend_from_slice(p.grad.as_slice()));
        b.visit_params("", &mut |_, p| gb.extend_from_slice(p.grad.as_slice()));
        assert_eq!(ga, gb);
    }
}
