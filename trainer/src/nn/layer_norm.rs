//! Layer normalisation over the feature dimension.

use super::chunks::rows_per_task;
use super::param::join;
use super::{Layer, Param, Parameters, Tensor};
use faer::Par;
use rayon::prelude::*;

/// `y = γ ⊙ (x − μ) / √(σ² + ε) + β` per row of `x: [batch, dim]`, where `μ` and `σ²` are the row's mean
/// and (biased) variance (Ba et al. 2016). `γ, β: [1, dim]` start at one and zero.
///
/// Backward, with `x̂ = (x − μ)·r`, `r = 1/√(σ² + ε)` and `g = dy ⊙ γ`:
/// `∂L/∂γ = Σ_rows dy ⊙ x̂`, `∂L/∂β = Σ_rows dy`, `∂L/∂x = r·(g − mean(g) − x̂·mean(g ⊙ x̂))`.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    /// `γ: [1, dim]`.
    pub gamma: Param,
    /// `β: [1, dim]`.
    pub beta: Param,
    /// `ε` added to the variance (1e-5, as in PyTorch).
    pub eps: f32,
    xhat: Tensor,
    rstd: Vec<f32>,
    out: Tensor,
    dx: Tensor,
}

impl LayerNorm {
    /// A layer norm over rows of width `dim`, with `γ = 1`, `β = 0`, `ε = 1e-5`.
    pub fn new(dim: usize) -> Self {
        Self {
            gamma: Param::new(Tensor::from_fn(1, dim, |_, _| 1.0)),
            beta: Param::new(Tensor::zeros(1, dim)),
            eps: 1e-5,
            xhat: Tensor::zeros(0, 0),
            rstd: Vec::new(),
            out: Tensor::zeros(0, 0),
            dx: Tensor::zeros(0, 0),
        }
    }
}

impl Parameters for LayerNorm {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        f(&join(prefix, "gamma"), &self.gamma);
        f(&join(prefix, "beta"), &self.beta);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        f(&join(prefix, "gamma"), &mut self.gamma);
        f(&join(prefix, "beta"), &mut self.beta);
    }
}

impl Layer for LayerNorm {
    fn forward(&mut self, x: &Tensor, par: Par) -> &Tensor {
        let dim = self.gamma.value.cols();
        assert_eq!(
            x.cols(),
            dim,
            "LayerNorm: input has {} features, layer expects {dim}",
            x.cols()
        );
        let n = dim as f32;
        self.xhat.resize(x.rows(), dim);
        self.out.resize(x.rows(), dim);
        self.rstd.resize(x.rows(), 0.0);
        let (gamma, beta, eps) = (
            self.gamma.value.as_slice(),
            self.beta.value.as_slice(),
            self.eps,
        );
        let x = x.as_slice();
        x.par_chunks(dim)
            .zip(self.xhat.as_mut_slice().par_chunks_mut(dim))
            .zip(self.out.as_mut_slice().par_chunks_mut(dim))
            .zip(self.rstd.par_iter_mut())
            .with_min_len(rows_per_task(par, x.len()))
            .for_each(|(((row, xhat), out), rstd)| {
                let mean = row.iter().sum::<f32>() / n;
                let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
                *rstd = 1.0 / (var + eps).sqrt();
                for (h, v) in xhat.iter_mut().zip(row) {
                    *h = (v - mean) * *rstd;
                }
                for (((y, h), g), b) in out.iter_mut().zip(&*xhat).zip(gamma).zip(beta) {
                    *y = g * h + b;
                }
            });
        &self.out
    }

    fn backward(&mut self, dy: &Tensor, par: Par) -> &Tensor {
        assert_eq!(
            dy.shape(),
            self.xhat.shape(),
            "LayerNorm::backward: gradient shape differs from the output"
        );
        let dim = dy.cols();
        let n = dim as f32;
        self.dx.resize(dy.rows(), dim);
        let gamma = self.gamma.value.as_slice();
        let (dgamma, dbeta) = (
            self.gamma.grad.as_mut_slice(),
            self.beta.grad.as_mut_slice(),
        );
        for (g_row, xhat) in dy
            .as_slice()
            .chunks(dim)
            .zip(self.xhat.as_slice().chunks(dim))
        {
            for ((dg, g), h) in dgamma.iter_mut().zip(g_row).zip(xhat) {
                *dg += g * h;
            }
            for (db, g) in dbeta.iter_mut().zip(g_row) {
                *db += g;
            }
        }
        let dy = dy.as_slice();
        dy.par_chunks(dim)
            .zip(self.xhat.as_slice().par_chunks(dim))
            .zip(self.dx.as_mut_slice().par_chunks_mut(dim))
            .zip(self.rstd.par_iter())
            .with_min_len(rows_per_task(par, dy.len()))
            .for_each(|(((g_row, xhat), dx), &rstd)| {
                let mut mean_g = 0.0f32;
                let mut mean_gx = 0.0f32;
                for i in 0..dim {
                    let g = g_row[i] * gamma[i];
                    mean_g += g;
                    mean_gx += g * xhat[i];
                }
                mean_g /= n;
                mean_gx /= n;
                for i in 0..dim {
                    dx[i] = rstd * (g_row[i] * gamma[i] - mean_g - xhat[i] * mean_gx);
                }
            });
        &self.dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{check_every_param_gets_gradient, check_layer, random};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn layer_norm_output_rows_have_zero_mean_and_unit_variance() {
        let x = random(4, 16, &mut ChaCha8Rng::seed_from_u64(5));
        let mut ln = LayerNorm::new(16);
        let y = ln.forward(&x, Par::Seq).clone();
        for r in 0..4 {
            let mean: f32 = y.row(r).iter().sum::<f32>() / 16.0;
            let var: f32 = y
                .row(r)
                .iter()
                .map(|v| (v - mean) * (v - mean))
                .sum::<f32>()
                / 16.0;
            assert!(
                mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-3,
                "row {r}: mean {mean}, var {var}"
            );
        }
    }

    #[test]
    fn layer_norm_gradients_match_finite_differences() {
        let mut ln = LayerNorm::new(6);
        // Move γ, β away from 1 and 0 so their gradients are not a special case.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        ln.gamma.value = random(1, 6, &mut rng);
        ln.beta.value = random(1, 6, &mut rng);
        check_layer(&mut ln, 3, 6, 31);
        check_every_param_gets_gradient(&mut ln, 3, 6, 32);
    }
}
