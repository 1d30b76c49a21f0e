//! The fully connected layer.

use super::init::{orthogonal, uniform, Init};
use super::param::join;
use super::{matmul, Layer, Param, Parameters, Tensor, Transpose};
use faer::{Accum, Par};
use rand_chacha::ChaCha8Rng;

/// `y = x·W + b` for a batch `x: [batch, in]`, with `W: [in, out]` (stored row-major, i.e. the transpose of
/// PyTorch's `weight`) and `b: [1, out]`.
///
/// Backward, for `dy = ∂L/∂y`: `∂L/∂W = xᵀ·dy`, `∂L/∂b = Σ_rows dy` (summed row 0, 1, 2, … in order),
/// `∂L/∂x = dy·Wᵀ`. All three products are faer matmuls.
#[derive(Clone, Debug)]
pub struct Linear {
    /// `W: [in, out]`.
    pub weight: Param,
    /// `b: [1, out]`.
    pub bias: Param,
    input: Tensor,
    out: Tensor,
    dx: Tensor,
}

impl Linear {
    /// A `[in → out]` layer initialised by `init`, drawing from `rng`.
    pub fn new(inputs: usize, outputs: usize, init: Init, rng: &mut ChaCha8Rng) -> Self {
        let (w, b) = match init {
            Init::Orthogonal { gain } => (
                orthogonal(inputs, outputs, gain, rng),
                Tensor::zeros(1, outputs),
            ),
            Init::Uniform => {
                let bound = 1.0 / (inputs as f32).sqrt();
                let w = uniform(inputs, outputs, bound, rng);
                (w, uniform(1, outputs, bound, rng))
            }
        };
        Self::from_weights(w, b)
    }

    /// A layer with the given `W: [in, out]` and `b: [1, out]`.
    pub fn from_weights(weight: Tensor, bias: Tensor) -> Self {
        assert_eq!(
            bias.shape(),
            [1, weight.cols()],
            "Linear: bias must be [1, {}]",
            weight.cols()
        );
        Self {
            weight: Param::new(weight),
            bias: Param::new(bias),
            input: Tensor::zeros(0, 0),
            out: Tensor::zeros(0, 0),
            dx: Tensor::zeros(0, 0),
        }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.weight.value.rows()
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.weight.value.cols()
    }

    /// `out = x·W + b` without caching anything (for callers that keep `x` themselves).
    pub fn apply(&self, x: &Tensor, out: &mut Tensor, par: Par) {
        assert_eq!(
            x.cols(),
            self.inputs(),
            "Linear: input has {} features, layer expects {}",
            x.cols(),
            self.inputs()
        );
        out.resize(x.rows(), self.outputs());
        let b = self.bias.value.as_slice();
        for r in 0..x.rows() {
            out.row_mut(r).copy_from_slice(b);
        }
        matmul(
            out,
            Accum::Add,
            x,
            Transpose::No,
            &self.weight.value,
            Transpose::No,
            par,
        );
    }

    /// Backward for an input `x` the caller kept: adds `xᵀ·dy` to `∂L/∂W` and the row sums of `dy` to
    /// `∂L/∂b`, and writes `dy·Wᵀ` into `dx` when it is given.
    pub fn backward_from(&mut self, x: &Tensor, dy: &Tensor, dx: Option<&mut Tensor>, par: Par) {
        assert_eq!(
            dy.shape(),
            [x.rows(), self.outputs()],
            "Linear::backward: gradient shape"
        );
        matmul(
            &mut self.weight.grad,
            Accum::Add,
            x,
            Transpose::Yes,
            dy,
            Transpose::No,
            par,
        );
        let db = self.bias.grad.as_mut_slice();
        for r in 0..dy.rows() {
            for (acc, g) in db.iter_mut().zip(dy.row(r)) {
                *acc += g;
            }
        }
        if let Some(dx) = dx {
            dx.resize(dy.rows(), self.inputs());
            matmul(
                dx,
                Accum::Replace,
                dy,
                Transpose::No,
                &self.weight.value,
                Transpose::Yes,
                par,
            );
        }
    }
}

impl Parameters for Linear {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        f(&join(prefix, "weight"), &self.weight);
        f(&join(prefix, "bias"), &self.bias);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        f(&join(prefix, "weight"), &mut self.weight);
        f(&join(prefix, "bias"), &mut self.bias);
    }
}

impl Layer for Linear {
    fn forward(&mut self, x: &Tensor, par: Par) -> &Tensor {
        self.input.clone_from(x);
        let mut out = std::mem::replace(&mut self.out, Tensor::zeros(0, 0));
        self.apply(x, &mut out, par);
        self.out = out;
        &self.out
    }

    fn backward(&mut self, dy: &Tensor, par: Par) -> &Tensor {
        let input = std::mem::replace(&mut self.input, Tensor::zeros(0, 0));
        let mut dx = std::mem::replace(&mut self.dx, Tensor::zeros(0, 0));
        self.backward_from(&input, dy, Some(&mut dx), par);
        self.input = input;
        self.dx = dx;
        &self.dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{check_every_param_gets_gradient, check_layer};
    use rand::SeedableRng;

    #[test]
    fn linear_forward_is_x_times_w_plus_b() {
        let w = Tensor::from_vec(2, 3, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let b = Tensor::from_vec(1, 3, vec![0.5, -0.5, 1.0]);
        let mut l = Linear::from_weights(w, b);
        let x = Tensor::from_vec(1, 2, vec![1.0, -1.0]);
        // [1, -1]·W = [1-4, 2-5, 3-6] = [-3, -3, -3]; + b.
        assert_eq!(l.forward(&x, Par::Seq).as_slice(), &[-2.5, -3.5, -2.0]);
    }

    #[test]
    fn linear_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut l = Linear::new(5, 4, Init::Uniform, &mut rng);
        check_layer(&mut l, 3, 5, 21);
        check_every_param_gets_gradient(&mut l, 3, 5, 22);
    }
}
