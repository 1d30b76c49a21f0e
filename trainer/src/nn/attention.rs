//! Multi-head self-attention over the tokens of each sample.

use super::param::join;
use super::softmax::{softmax_backward_in_place, softmax_in_place};
use super::{Init, Layer, Linear, Param, Parameters, Tensor};
use crate::{Result, TrainError};
use faer::linalg::matmul::matmul;
use faer::{Accum, Par};
use rand_chacha::ChaCha8Rng;

/// Scaled dot-product self-attention with `heads` heads (Vaswani et al. 2017, eq. 1):
/// `Q = xW_q + b_q`, `K = xW_k + b_k`, `V = xW_v + b_v`; per sample and head
/// `A_h = softmax(Q_h K_hᵀ / √d_h) V_h`; `y = [A_1 … A_H] W_o + b_o`.
///
/// Input and output `[batch · tokens, dim]` (token `t` of sample `b` is row `b·tokens + t`), with
/// `d_h = dim / heads`. The key bias `b_k` is held at zero and is not a parameter: it adds the same
/// `q·b_k` to every score in a softmax row, so it can never change the output or get a gradient. No mask and no residual: callers add `x + y` and a [`super::LayerNorm`] as they need.
///
/// Backward, per sample and head, with `P` the attention weights and `dA` the gradient at `A_h`:
/// `dV = Pᵀ dA`, `dP = dA Vᵀ`, `dS = P ⊙ (dP − rowsum(dP ⊙ P))`, `dQ = dS K / √d_h`, `dK = dSᵀ Q / √d_h`.
#[derive(Clone, Debug)]
pub struct MultiHeadAttention {
    /// Query projection `[dim, dim]`.
    pub q: Linear,
    /// Key projection `[dim, dim]`.
    pub k: Linear,
    /// Value projection `[dim, dim]`.
    pub v: Linear,
    /// Output projection `[dim, dim]`.
    pub o: Linear,
    /// Number of heads.
    pub heads: usize,
    /// Tokens per sample.
    pub tokens: usize,
    input: Tensor,
    qkv: [Tensor; 3],
    /// Attention weights: `[batch · heads · tokens, tokens]`, row `(b·heads + h)·tokens + i`.
    probs: Tensor,
    attended: Tensor,
    out: Tensor,
    dattended: Tensor,
    dqkv: [Tensor; 3],
    dx: Tensor,
}

impl MultiHeadAttention {
    /// Attention over `tokens` tokens of width `dim` with `heads` heads; projections are orthogonal with
    /// gain 1.
    pub fn new(dim: usize, heads: usize, tokens: usize, rng: &mut ChaCha8Rng) -> Result<Self> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            return Err(TrainError::InvalidNetwork(format!(
                "attention width {dim} is not divisible by {heads} heads"
            )));
        }
        let mut lin = || Linear::new(dim, dim, Init::Orthogonal { gain: 1.0 }, rng);
        let z = || Tensor::zeros(0, 0);
        Ok(Self {
            q: lin(),
            k: lin(),
            v: lin(),
            o: lin(),
            heads,
            tokens,
            input: z(),
            qkv: [z(), z(), z()],
            probs: z(),
            attended: z(),
            out: z(),
            dattended: z(),
            dqkv: [z(), z(), z()],
            dx: z(),
        })
    }

    fn dims(&self, rows: usize) -> (usize, usize, usize) {
        let t = self.tokens;
        assert!(
            t > 0 && rows.is_multiple_of(t),
            "MultiHeadAttention: {rows} rows is not a whole number of {t}-token sets"
        );
        (rows / t, t, self.q.inputs() / self.heads)
    }
}

impl Parameters for MultiHeadAttention {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        self.q.visit_params(&join(prefix, "q"), f);
        f(&join(prefix, "k.weight"), &self.k.weight);
        self.v.visit_params(&join(prefix, "v"), f);
        self.o.visit_params(&join(prefix, "o"), f);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.q.visit_params_mut(&join(prefix, "q"), f);
        f(&join(prefix, "k.weight"), &mut self.k.weight);
        self.v.visit_params_mut(&join(prefix, "v"), f);
        self.o.visit_params_mut(&join(prefix, "o"), f);
    }
}

impl Layer for MultiHeadAttention {
    fn forward(&mut self, x: &Tensor, par: Par) -> &Tensor {
        let (batch, t, dh) = self.dims(x.rows());
        let dim = self.q.inputs();
        self.input.clone_from(x);
        let [q, k, v] = &mut self.qkv;
        self.q.apply(x, q, par);
        self.k.apply(x, k, par);
        self.v.apply(x, v, par);
        let scale = 1.0 / (dh as f32).sqrt();
        self.probs.resize(batch * self.heads * t, t);
        self.attended.resize(x.rows(), dim);
        for b in 0..batch {
            for h in 0..self.heads {
                let (r0, c0, p0) = (b * t, h * dh, (b * self.heads + h) * t);
                let qh = q.view().submatrix(r0, c0, t, dh);
                let kh = k.view().submatrix(r0, c0, t, dh);
                let vh = v.view().submatrix(r0, c0, t, dh);
                let s = self.probs.view_mut().submatrix_mut(p0, 0, t, t);
                matmul(s, Accum::Replace, qh, kh.transpose(), scale, Par::Seq);
                for i in p0..p0 + t {
                    softmax_in_place(self.probs.row_mut(i));
                }
                let p = self.probs.view().submatrix(p0, 0, t, t);
                let a = self.attended.view_mut().submatrix_mut(r0, c0, t, dh);
                matmul(a, Accum::Replace, p, vh, 1.0, Par::Seq);
            }
        }
        self.o.apply(&self.attended, &mut self.out, par);
        &self.out
    }

    fn backward(&mut self, dy: &Tensor, par: Par) -> &Tensor {
        let (batch, t, dh) = self.dims(dy.rows());
        let dim = self.q.inputs();
        self.o
            .backward_from(&self.attended, dy, Some(&mut self.dattended), par);
        let da = &self.dattended;
        let scale = 1.0 / (dh as f32).sqrt();
        let [q, k, v] = &self.qkv;
        let [dq, dk, dv] = &mut self.dqkv;
        for g in [&mut *dq, &mut *dk, &mut *dv] {
            g.resize(dy.rows(), dim);
        }
        let mut ds = Tensor::zeros(t, t);
        for b in 0..batch {
            for h in 0..self.heads {
                let (r0, c0, p0) = (b * t, h * dh, (b * self.heads + h) * t);
                let p = self.probs.view().submatrix(p0, 0, t, t);
                let dah = da.view().submatrix(r0, c0, t, dh);
                let (qh, kh, vh) = (
                    q.view().submatrix(r0, c0, t, dh),
                    k.view().submatrix(r0, c0, t, dh),
                    v.view().submatrix(r0, c0, t, dh),
                );
                matmul(
                    dv.view_mut().submatrix_mut(r0, c0, t, dh),
                    Accum::Replace,
                    p.transpose(),
                    dah,
                    1.0,
                    Par::Seq,
                );
                matmul(
                    ds.view_mut(),
                    Accum::Replace,
                    dah,
                    vh.transpose(),
                    1.0,
                    Par::Seq,
                );
                for i in 0..t {
                    softmax_backward_in_place(ds.row_mut(i), self.probs.row(p0 + i));
                }
                matmul(
                    dq.view_mut().submatrix_mut(r0, c0, t, dh),
                    Accum::Replace,
                    ds.view(),
                    kh,
                    scale,
                    Par::Seq,
                );
                matmul(
                    dk.view_mut().submatrix_mut(r0, c0, t, dh),
                    Accum::Replace,
                    ds.view().transpose(),
                    qh,
                    scale,
                    Par::Seq,
                );
            }
        }
        // x fed all three projections, so its gradient is the sum of the three input gradients.
        let x = &self.input;
        self.dx.resize(dy.rows(), dim);
        self.dx.fill_zero();
        for (lin, g) in [
            (&mut self.q, &*dq),
            (&mut self.k, &*dk),
            (&mut self.v, &*dv),
        ] {
            lin.backward_from(x, g, None, par);
            super::matmul(
                &mut self.dx,
                Accum::Add,
                g,
                super::Transpose::No,
                &lin.weight.value,
                super::Transpose::Yes,
                par,
            );
        }
        &self.dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{check_every_param_gets_gradient, check_layer, random};
    use rand::SeedableRng;

    #[test]
    fn attention_matches_a_naive_f64_implementation() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (dim, heads, t) = (4, 2, 3);
        let mut mha = MultiHeadAttention::new(dim, heads, t, &mut rng).unwrap();
        let x = random(2 * t, dim, &mut rng);
        let y = mha.forward(&x, Par::Seq).clone();
        let proj = |l: &Linear, row: &[f32]| -> Vec<f64> {
            (0..dim)
                .map(|j| {
                    l.bias.value.get(0, j) as f64
                        + (0..dim)
                            .map(|i| row[i] as f64 * l.weight.value.get(i, j) as f64)
                            .sum::<f64>()
                })
                .collect()
        };
        for b in 0..2 {
            let rows: Vec<&[f32]> = (0..t).map(|i| x.row(b * t + i)).collect();
            let (q, k, v): (Vec<_>, Vec<_>, Vec<_>) = (
                rows.iter().map(|r| proj(&mha.q, r)).collect(),
                rows.iter().map(|r| proj(&mha.k, r)).collect(),
                rows.iter().map(|r| proj(&mha.v, r)).collect(),
            );
            for (i, qi) in q.iter().enumerate() {
                let mut concat = vec![0.0f64; dim];
                for h in 0..heads {
                    let cols = h * 2..h * 2 + 2;
                    let s: Vec<f64> = (0..t)
                        .map(|j| cols.clone().map(|c| qi[c] * k[j][c]).sum::<f64>() / 2f64.sqrt())
                        .collect();
                    let z: f64 = s.iter().map(|v| v.exp()).sum();
                    for c in cols {
                        concat[c] = (0..t).map(|j| s[j].exp() / z * v[j][c]).sum();
                    }
                }
                let row: Vec<f32> = concat.iter().map(|v| *v as f32).collect();
                for (j, want) in proj(&mha.o, &row).iter().enumerate() {
                    let got = y.get(b * t + i, j) as f64;
                    assert!(
                        (got - want).abs() < 1e-5,
                        "sample {b} token {i} out {j}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn attention_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut mha = MultiHeadAttention::new(4, 2, 3, &mut rng).unwrap();
        // Non-zero biases, so their gradients are tested away from a special point.
        mha.visit_params_mut("", &mut |name, p| {
            if name.ends_with("bias") {
                p.value = random(1, 4, &mut rng);
            }
        });
        check_layer(&mut mha, 6, 4, 61);
        check_every_param_gets_gradient(&mut mha, 6, 4, 62);
    }

    #[test]
    fn attention_rejects_a_width_not_divisible_by_heads() {
        let err = MultiHeadAttention::new(6, 4, 2, &mut ChaCha8Rng::seed_from_u64(0)).unwrap_err();
        assert!(
            err.to_string().contains("not divisible by 4 heads"),
            "{err}"
        );
    }
}
