//! Attention pooling: a learned query attends over the tokens of each sample.

use super::param::join;
use super::softmax::{softmax_backward_in_place, softmax_in_place};
use super::{init::normal, Init, Layer, Linear, Param, Parameters, Tensor};
use crate::{Result, TrainError};
use faer::Par;
use rand_chacha::ChaCha8Rng;

/// Pools `[batch · tokens, dim]` to `[batch, dim]` with a learned query `q: [1, dim]` and `heads` heads:
/// `K = xW_k`, `V = xW_v + b_v`; per sample and head `a_t = softmax_t(q_h · K_{t,h} / √d_h)` and
/// `y_h = Σ_t a_t V_{t,h}`; `y = [y_1 … y_H]` (the pooling-by-multihead-attention of Set Transformer,
/// Lee et al. 2019, without its output MLP). `K` has no bias: it would shift every score of a sample equally.
///
/// Backward, per sample and head, with `g = ∂L/∂y_h`: `∂L/∂V_{t,h} = a_t g`, `∂L/∂a_t = g · V_{t,h}`,
/// `∂L/∂s = a ⊙ (∂L/∂a − Σ_t a_t ∂L/∂a_t)`, `∂L/∂q_h = Σ_t ∂L/∂s_t K_{t,h} / √d_h`,
/// `∂L/∂K_{t,h} = ∂L/∂s_t q_h / √d_h`.
#[derive(Clone, Debug)]
pub struct AttentionPool {
    /// The learned query `[1, dim]`.
    pub query: Param,
    /// Key projection `[dim, dim]` (its bias is unused and stays zero).
    pub k: Linear,
    /// Value projection `[dim, dim]`.
    pub v: Linear,
    /// Number of heads.
    pub heads: usize,
    /// Tokens per sample.
    pub tokens: usize,
    input: Tensor,
    keys: Tensor,
    values: Tensor,
    /// `[batch · heads, tokens]` attention weights.
    weights: Tensor,
    out: Tensor,
    dkeys: Tensor,
    dvalues: Tensor,
    dx: Tensor,
}

impl AttentionPool {
    /// Pooling over `tokens` tokens of width `dim` with `heads` heads. The query starts as `N(0, 1/dim)`
    /// samples, the projections orthogonal with gain 1.
    pub fn new(dim: usize, heads: usize, tokens: usize, rng: &mut ChaCha8Rng) -> Result<Self> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            return Err(TrainError::InvalidNetwork(format!(
                "pooling width {dim} is not divisible by {heads} heads"
            )));
        }
        let query = Tensor::from_fn(1, dim, |_, _| (normal(rng) / (dim as f64).sqrt()) as f32);
        let k = Linear::new(dim, dim, Init::Orthogonal { gain: 1.0 }, rng);
        let v = Linear::new(dim, dim, Init::Orthogonal { gain: 1.0 }, rng);
        let z = || Tensor::zeros(0, 0);
        Ok(Self {
            query: Param::new(query),
            k,
            v,
            heads,
            tokens,
            input: z(),
            keys: z(),
            values: z(),
            weights: z(),
            out: z(),
            dkeys: z(),
            dvalues: z(),
            dx: z(),
        })
    }

    /// The attention weights of the last forward pass, `[batch · heads, tokens]` (row `b·heads + h`).
    pub fn attention_weights(&self) -> &Tensor {
        &self.weights
    }
}

impl Parameters for AttentionPool {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        f(&join(prefix, "query"), &self.query);
        f(&join(prefix, "k.weight"), &self.k.weight);
        self.v.visit_params(&join(prefix, "v"), f);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        f(&join(prefix, "query"), &mut self.query);
        f(&join(prefix, "k.weight"), &mut self.k.weight);
        self.v.visit_params_mut(&join(prefix, "v"), f);
    }
}

impl Layer for AttentionPool {
    fn forward(&mut self, x: &Tensor, par: Par) -> &Tensor {
        let t = self.tokens;
        assert!(
            t > 0 && x.rows().is_multiple_of(t),
            "AttentionPool: {} rows is not a whole number of {t}-token sets",
            x.rows()
        );
        let (batch, dim) = (x.rows() / t, self.query.value.cols());
        let dh = dim / self.heads;
        let scale = 1.0 / (dh as f32).sqrt();
        self.input.clone_from(x);
        self.k.apply(x, &mut self.keys, par);
        self.v.apply(x, &mut self.values, par);
        self.weights.resize(batch * self.heads, t);
        self.out.resize(batch, dim);
        self.out.fill_zero();
        let q = self.query.value.as_slice();
        for b in 0..batch {
            for h in 0..self.heads {
                let cols = h * dh..(h + 1) * dh;
                let w = self.weights.row_mut(b * self.heads + h);
                for (i, s) in w.iter_mut().enumerate() {
                    let key = &self.keys.row(b * t + i)[cols.clone()];
                    *s = key
                        .iter()
                        .zip(&q[cols.clone()])
                        .map(|(a, b)| a * b)
                        .sum::<f32>()
                        * scale;
                }
                softmax_in_place(w);
                let w = self.weights.row(b * self.heads + h);
                let y = &mut self.out.row_mut(b)[cols.clone()];
                for (i, a) in w.iter().enumerate() {
                    let val = &self.values.row(b * t + i)[cols.clone()];
                    y.iter_mut().zip(val).for_each(|(y, v)| *y += a * v);
                }
            }
        }
        &self.out
    }

    fn backward(&mut self, dy: &Tensor, par: Par) -> &Tensor {
        assert_eq!(
            dy.shape(),
            self.out.shape(),
            "AttentionPool::backward: gradient shape differs from the output"
        );
        let (t, dim) = (self.tokens, dy.cols());
        let dh = dim / self.heads;
        let scale = 1.0 / (dh as f32).sqrt();
        self.dkeys.resize(self.input.rows(), dim);
        self.dvalues.resize(self.input.rows(), dim);
        let q = self.query.value.as_slice();
        let dq = self.query.grad.as_mut_slice();
        let mut ds = vec![0.0f32; t];
        for b in 0..dy.rows() {
            for h in 0..self.heads {
                let cols = h * dh..(h + 1) * dh;
                let g = &dy.row(b)[cols.clone()];
                let w = self.weights.row(b * self.heads + h);
                for i in 0..t {
                    let val = &self.values.row(b * t + i)[cols.clone()];
                    ds[i] = g.iter().zip(val).map(|(a, b)| a * b).sum();
                    let dval = &mut self.dvalues.row_mut(b * t + i)[cols.clone()];
                    dval.iter_mut().zip(g).for_each(|(d, g)| *d = w[i] * g);
                }
                softmax_backward_in_place(&mut ds, w);
                for (i, dsi) in ds.iter().enumerate() {
                    let key = &self.keys.row(b * t + i)[cols.clone()];
                    dq[cols.clone()]
                        .iter_mut()
                        .zip(key)
                        .for_each(|(d, k)| *d += dsi * scale * k);
                    let dkey = &mut self.dkeys.row_mut(b * t + i)[cols.clone()];
                    dkey.iter_mut()
                        .zip(&q[cols.clone()])
                        .for_each(|(d, q)| *d = dsi * scale * q);
                }
            }
        }
        self.k
            .backward_from(&self.input, &self.dkeys, Some(&mut self.dx), par);
        let mut dxv = Tensor::zeros(0, 0);
        self.v
            .backward_from(&self.input, &self.dvalues, Some(&mut dxv), par);
        self.dx
            .as_mut_slice()
            .iter_mut()
            .zip(dxv.as_slice())
            .for_each(|(a, b)| *a += b);
        &self.dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{check_every_param_gets_gradient, check_layer, random};
    use rand::SeedableRng;

    #[test]
    fn attention_pool_of_identical_tokens_returns_their_value() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let mut pool = AttentionPool::new(4, 2, 3, &mut rng).unwrap();
        let token = random(1, 4, &mut rng);
        let x = Tensor::from_fn(3, 4, |_, c| token.get(0, c));
        let y = pool.forward(&x, Par::Seq).clone();
        let mut v = Tensor::zeros(0, 0);
        pool.v.apply(&token, &mut v, Par::Seq);
        for (a, b) in y.as_slice().iter().zip(v.as_slice()) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        assert!(pool
            .attention_weights()
            .as_slice()
            .iter()
            .all(|w| (w - 1.0 / 3.0).abs() < 1e-6));
    }

    #[test]
    fn attention_pool_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let mut pool = AttentionPool::new(4, 2, 3, &mut rng).unwrap();
        pool.v.bias.value = random(1, 4, &mut rng);
        check_layer(&mut pool, 6, 4, 71);
        check_every_param_gets_gradient(&mut pool, 6, 4, 72);
    }
}
