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
/// `q·b_k` to every score in a softmax row, so it can never change the output or get a gradient. No
/// residual: callers add `x + y` and a [`super::LayerNorm`] as they need. An optional attention mask
/// ([`MultiHeadAttention::with_mask`]) removes pairs `(i, j)` from token `i`'s softmax (score −∞, so
/// weight 0 and no gradient through it), e.g. the causal mask of a decoder.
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
    /// `allowed[i·tokens + j]`: token `i` may attend to token `j`. Empty: every pair is allowed.
    allowed: Vec<bool>,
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
            allowed: Vec::new(),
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

    /// The same attention restricted to the pairs where `allowed(i, j)` holds (token `i` attends to
    /// token `j`). Every token must be allowed at least one token, or its softmax would be empty.
    pub fn with_mask(mut self, allowed: impl Fn(usize, usize) -> bool) -> Result<Self> {
        let t = self.tokens;
        if t > 64 {
            return Err(TrainError::InvalidNetwork(format!(
                "a masked attention takes at most 64 tokens, not {t}"
            )));
        }
        let mask: Vec<bool> = (0..t * t).map(|k| allowed(k / t, k % t)).collect();
        if let Some(i) = (0..t).find(|&i| !mask[i * t..(i + 1) * t].contains(&true)) {
            return Err(TrainError::InvalidNetwork(format!(
                "attention mask leaves token {i} of {t} with nothing to attend to"
            )));
        }
        self.allowed = if mask.iter().all(|&m| m) {
            Vec::new()
        } else {
            mask
        };
        Ok(self)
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

/// Softmax over the entries where `allowed` holds; the others become exactly 0 (so they neither
/// contribute to the output nor, through `softmax_backward_in_place`, get a gradient).
fn masked_softmax_in_place(row: &mut [f32], allowed: &[bool]) {
    let mut kept = [0.0f32; 64];
    let mut n = 0;
    for (s, &ok) in row.iter().zip(allowed) {
        if ok {
            kept[n] = *s;
            n += 1;
        }
    }
    softmax_in_place(&mut kept[..n]);
    let mut k = 0;
    for (s, &ok) in row.iter_mut().zip(allowed) {
        if ok {
            *s = kept[k];
            k += 1;
        } else {
            *s = 0.0;
        }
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
                for i in 0..t {
                    let row = self.probs.row_mut(p0 + i);
                    if self.allowed.is_empty() {
                        softmax_in_place(row);
                    } else {
                        masked_softmax_in_place(row, &self.allowed[i * t..(i + 1) * t]);
                    }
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
    fn masked_attention_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut mha = MultiHeadAttention::new(4, 2, 4, &mut rng)
            .unwrap()
            .with_mask(|i, j| j <= i)
            .unwrap();
        check_layer(&mut mha, 8, 4, 63);
        check_every_param_gets_gradient(&mut mha, 8, 4, 64);
    }

    /// Under the causal mask a token's output depends on itself and the tokens before it only:
    /// changing the last token leaves every earlier output bit-identical.
    #[test]
    fn causal_mask_hides_later_tokens_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let (dim, t) = (4, 4);
        let mut mha = MultiHeadAttention::new(dim, 2, t, &mut rng)
            .unwrap()
            .with_mask(|i, j| j <= i)
            .unwrap();
        let x = random(t, dim, &mut rng);
        let y = mha.forward(&x, Par::Seq).clone();
        let mut x2 = x.clone();
        x2.row_mut(t - 1)[1] += 0.5;
        let y2 = mha.forward(&x2, Par::Seq).clone();
        assert_eq!(
            &y2.as_slice()[..(t - 1) * dim],
            &y.as_slice()[..(t - 1) * dim]
        );
        assert_ne!(y2.row(t - 1), y.row(t - 1));
        // The first token sees only itself: its output is the value of itself, projected.
        let mut x3 = x.clone();
        x3.row_mut(0)[0] += 0.5;
        let y3 = mha.forward(&x3, Par::Seq).clone();
        assert!((1..t).all(|r| y3.row(r) != y.row(r)));
    }

    #[test]
    fn attention_mask_must_leave_every_token_something() {
        let mha = MultiHeadAttention::new(4, 2, 3, &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        let err = mha.with_mask(|i, j| i != 1 && j <= i).unwrap_err();
        assert!(err.to_string().contains("token 1 of 3"), "{err}");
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
