//! A pre-LayerNorm Transformer encoder block over the tokens of each sample.

use super::param::join;
use super::{Init, Layer, LayerNorm, Mlp, MultiHeadAttention, Param, Parameters, Tensor};
use crate::Result;
use faer::Par;
use rand_chacha::ChaCha8Rng;

/// `h = x + MHA(LN₁(x))`, `y = h + MLP(LN₂(h))` (Vaswani et al. 2017 with the pre-norm placement of
/// Xiong et al. 2020; the encoder blocks of the UniDexGrasp++ vision backbone, appendix B.2). The MLP is
/// `dim → hidden → dim` with ELU between (the activation of the other networks here).
///
/// Input and output `[batch · tokens, dim]` (token `t` of sample `b` is row `b·tokens + t`).
/// Backward: `∂L/∂h = ∂L/∂y + LN₂ᵀ MLPᵀ ∂L/∂y`, `∂L/∂x = ∂L/∂h + LN₁ᵀ MHAᵀ ∂L/∂h`.
#[derive(Clone, Debug)]
pub struct TransformerBlock {
    /// The norm before attention.
    pub ln1: LayerNorm,
    /// Self-attention over the tokens.
    pub attn: MultiHeadAttention,
    /// The norm before the MLP.
    pub ln2: LayerNorm,
    /// The feed-forward MLP `dim → hidden → dim`.
    pub mlp: Mlp,
    h: Tensor,
    out: Tensor,
    dh: Tensor,
    dx: Tensor,
}

impl TransformerBlock {
    /// A block over `tokens` tokens of width `dim`, `heads` heads and an MLP of width `hidden`. The
    /// MLP's output layer starts orthogonal with gain 1 (so the residual branch starts at full
    /// strength like the attention's).
    pub fn new(
        dim: usize,
        heads: usize,
        hidden: usize,
        tokens: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let attn = MultiHeadAttention::new(dim, heads, tokens, rng)?;
        let mlp = Mlp::new(dim, &[hidden], dim, Init::Orthogonal { gain: 1.0 }, rng);
        let z = || Tensor::zeros(0, 0);
        Ok(Self {
            ln1: LayerNorm::new(dim),
            attn,
            ln2: LayerNorm::new(dim),
            mlp,
            h: z(),
            out: z(),
            dh: z(),
            dx: z(),
        })
    }
}

impl TransformerBlock {
    /// The same block with its attention restricted by `allowed(i, j)` (token `i` attends to token
    /// `j`; see [`MultiHeadAttention::with_mask`]).
    pub fn with_mask(mut self, allowed: impl Fn(usize, usize) -> bool) -> Result<Self> {
        self.attn = self.attn.with_mask(allowed)?;
        Ok(self)
    }
}

fn add_into(out: &mut Tensor, a: &Tensor, b: &Tensor) {
    out.resize(a.rows(), a.cols());
    for ((o, x), y) in out
        .as_mut_slice()
        .iter_mut()
        .zip(a.as_slice())
        .zip(b.as_slice())
    {
        *o = x + y;
    }
}

impl Parameters for TransformerBlock {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param)) {
        self.ln1.visit_params(&join(prefix, "ln1"), f);
        self.attn.visit_params(&join(prefix, "attn"), f);
        self.ln2.visit_params(&join(prefix, "ln2"), f);
        self.mlp.visit_params(&join(prefix, "mlp"), f);
    }

    fn visit_params_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.ln1.visit_params_mut(&join(prefix, "ln1"), f);
        self.attn.visit_params_mut(&join(prefix, "attn"), f);
        self.ln2.visit_params_mut(&join(prefix, "ln2"), f);
        self.mlp.visit_params_mut(&join(prefix, "mlp"), f);
    }
}

impl Layer for TransformerBlock {
    fn forward(&mut self, x: &Tensor, par: Par) -> &Tensor {
        let n1 = self.ln1.forward(x, par).clone();
        let a = self.attn.forward(&n1, par);
        add_into(&mut self.h, x, a);
        let n2 = self.ln2.forward(&self.h, par).clone();
        let m = self.mlp.forward(&n2, par);
        add_into(&mut self.out, &self.h, m);
        &self.out
    }

    fn backward(&mut self, dy: &Tensor, par: Par) -> &Tensor {
        let dn2 = self.mlp.backward(dy, par).clone();
        let dm = self.ln2.backward(&dn2, par);
        add_into(&mut self.dh, dy, dm);
        let dn1 = self.attn.backward(&self.dh, par).clone();
        let dx1 = self.ln1.backward(&dn1, par);
        add_into(&mut self.dx, &self.dh, dx1);
        &self.dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{check_every_param_gets_gradient, check_layer};
    use rand::SeedableRng;

    #[test]
    fn transformer_block_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut block = TransformerBlock::new(8, 2, 12, 3, &mut rng).unwrap();
        check_layer(&mut block, 6, 8, 61);
    }

    #[test]
    fn transformer_block_every_parameter_gets_a_gradient() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let mut block = TransformerBlock::new(8, 2, 12, 4, &mut rng).unwrap();
        check_every_param_gets_gradient(&mut block, 8, 8, 62);
    }

    /// Tokens are a set: permuting the tokens of a sample permutes the outputs the same way, and
    /// samples do not see each other.
    #[test]
    fn transformer_block_is_token_permutation_equivariant_and_per_sample() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let mut block = TransformerBlock::new(8, 2, 12, 3, &mut rng).unwrap();
        let x = crate::nn::gradcheck::random(6, 8, &mut rng);
        let y = block.forward(&x, Par::Seq).clone();
        let order = [2, 0, 1, 3, 4, 5];
        let xp = Tensor::from_fn(6, 8, |r, c| x.get(order[r], c));
        let yp = block.forward(&xp, Par::Seq).clone();
        for r in 0..6 {
            for c in 0..8 {
                assert!((yp.get(r, c) - y.get(order[r], c)).abs() < 1e-5);
            }
        }
        // Changing the second sample leaves the first one's outputs unchanged.
        let mut x2 = x.clone();
        x2.row_mut(4)[0] += 1.0;
        let y2 = block.forward(&x2, Par::Seq).clone();
        assert_eq!(&y2.as_slice()[..24], &y.as_slice()[..24]);
        assert_ne!(&y2.as_slice()[24..], &y.as_slice()[24..]);
    }
}
