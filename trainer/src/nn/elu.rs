//! The ELU activation.

use super::exp::fast_expm1;
use super::wide::widened;
use super::{Layer, Param, Parameters, Tensor};
use faer::Par;

/// `ELU(x) = x` for `x > 0`, `α·(eᵡ − 1)` otherwise (Clevert et al. 2016), elementwise on any shape.
///
/// Backward uses only the cached output: `∂y/∂x = 1` where `y > 0`, `y + α` elsewhere (valid for `α > 0`).
#[derive(Clone, Debug)]
pub struct Elu {
    /// The `α` of the negative branch (1.0 in the PPO networks).
    pub alpha: f32,
    out: Tensor,
    dx: Tensor,
}

impl Elu {
    /// An ELU with the given `α > 0`.
    pub fn new(alpha: f32) -> Self {
        assert!(alpha > 0.0, "Elu: alpha must be positive, got {alpha}");
        Self {
            alpha,
            out: Tensor::zeros(0, 0),
            dx: Tensor::zeros(0, 0),
        }
    }
}

impl Default for Elu {
    fn default() -> Self {
        Self::new(1.0)
    }
}

widened! {
    /// Replaces every `x` in `v` by `ELU(x)` (at the CPU's vector width, the same bits).
    pub(crate) fn elu_in_place / elu_in_place_base(v: &mut [f32], alpha: f32) {
        for x in v.iter_mut() {
            let neg = alpha * fast_expm1(x.min(0.0));
            *x = if *x > 0.0 { *x } else { neg };
        }
    }
}

widened! {
    /// Multiplies every gradient in `g` by `ELU'` evaluated from the ELU outputs `y`.
    pub(crate) fn elu_backward_in_place / elu_backward_in_place_base(g: &mut [f32], y: &[f32], alpha: f32) {
        assert_eq!(g.len(), y.len());
        for (g, &y) in g.iter_mut().zip(y) {
            let d = if y > 0.0 { 1.0 } else { y + alpha };
            *g *= d;
        }
    }
}

impl Parameters for Elu {
    fn visit_params(&self, _: &str, _: &mut dyn FnMut(&str, &Param)) {}
    fn visit_params_mut(&mut self, _: &str, _: &mut dyn FnMut(&str, &mut Param)) {}
}

impl Layer for Elu {
    fn forward(&mut self, x: &Tensor, _: Par) -> &Tensor {
        self.out.clone_from(x);
        elu_in_place(self.out.as_mut_slice(), self.alpha);
        &self.out
    }

    fn backward(&mut self, dy: &Tensor, _: Par) -> &Tensor {
        assert_eq!(
            dy.shape(),
            self.out.shape(),
            "Elu::backward: gradient shape differs from the output"
        );
        self.dx.clone_from(dy);
        elu_backward_in_place(self.dx.as_mut_slice(), self.out.as_slice(), self.alpha);
        &self.dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ELU and its backward at the CPU's vector width keep the baseline build's bits over the
    /// whole range of `exp`'s clamp, zero, NaN and an odd length.
    #[test]
    fn widened_elu_has_the_baseline_bits() {
        let mut x: Vec<f32> = (0..20_011).map(|i| -95.0 + i as f32 * 0.0095).collect();
        x.extend([0.0, -0.0, f32::NAN, 1e-30, -1e-30, f32::MIN_POSITIVE]);
        let (mut wide, mut base) = (x.clone(), x.clone());
        elu_in_place(&mut wide, 1.0);
        elu_in_place_base(&mut base, 1.0);
        let bits = |v: &[f32]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&wide), bits(&base), "{:?}", crate::nn::wide::level());
        let g: Vec<f32> = x.iter().map(|v| v * 0.3 - 1.0).collect();
        let (mut gw, mut gb) = (g.clone(), g);
        elu_backward_in_place(&mut gw, &wide, 1.0);
        elu_backward_in_place_base(&mut gb, &base, 1.0);
        assert_eq!(bits(&gw), bits(&gb));
    }
    use crate::nn::gradcheck::check_layer;

    #[test]
    fn elu_matches_its_definition() {
        let x = Tensor::from_vec(1, 5, vec![-3.0, -0.5, 0.0, 0.25, 2.0]);
        let mut elu = Elu::new(1.0);
        let y = elu.forward(&x, Par::Seq).clone();
        for (a, b) in y.as_slice().iter().zip(x.as_slice()) {
            let want = if *b > 0.0 {
                *b as f64
            } else {
                (*b as f64).exp_m1()
            };
            assert!((*a as f64 - want).abs() < 1e-7, "{a} vs {want}");
        }
    }

    #[test]
    fn elu_gradient_matches_finite_differences() {
        let mut elu = Elu::new(1.0);
        check_layer(&mut elu, 3, 7, 11);
    }
}
