//! Trainable parameters and the traits every layer implements.

use super::Tensor;
use faer::Par;

/// One trainable tensor and the gradient of the loss with respect to it (same shape).
///
/// Backward passes *add* into `grad`, so a layer used twice in one step receives both contributions; call
/// [`Parameters::zero_grad`] before each step.
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    /// The current value.
    pub value: Tensor,
    /// `∂loss/∂value`, accumulated by backward passes.
    pub grad: Tensor,
}

impl Param {
    /// A parameter with the given value and a zero gradient.
    pub fn new(value: Tensor) -> Self {
        let grad = Tensor::zeros(value.rows(), value.cols());
        Self { value, grad }
    }
}

/// Anything that owns named parameters. Names are dotted paths (`layers.0.weight`); the visiting order is
/// fixed by the network's structure and is the order used for gradient-norm sums, Adam state and
/// checkpoints.
pub trait Parameters {
    /// Calls `f(name, param)` for every parameter, each name prefixed by `prefix`.
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param));

    /// Calls `f(name, param)` for every parameter, mutably, in the same order as [`Parameters::visit_params`].
    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param));

    /// Sets every gradient to zero.
    fn zero_grad(&mut self) {
        self.visit_params_mut("", &mut |_, p| p.grad.fill_zero());
    }

    /// Total number of scalar parameters.
    fn param_count(&self) -> usize {
        let mut n = 0;
        self.visit_params("", &mut |_, p| n += p.value.as_slice().len());
        n
    }
}

/// A differentiable map from a `[rows, in]` batch to a `[rows', out]` batch.
///
/// `forward` keeps what `backward` needs; `backward` must follow the `forward` whose output it
/// differentiates. It returns `∂loss/∂input` and adds the parameter gradients into each [`Param::grad`].
pub trait Layer: Parameters {
    /// Computes the output for `x` and caches what the backward pass needs.
    fn forward(&mut self, x: &Tensor, par: Par) -> &Tensor;

    /// Given `dy = ∂loss/∂output` of the last forward, accumulates parameter gradients and returns
    /// `∂loss/∂input`.
    fn backward(&mut self, dy: &Tensor, par: Par) -> &Tensor;
}

/// Joins a prefix and a name with a dot (`"" + "w"` is `"w"`).
pub(crate) fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}
