//! Offsets of every section of a diffusion blob, computed from its dimensions alone (shared by
//! the reader and the writer).

use super::{
    DIFFUSION_HEADER_LEN, MAX_ACT, MAX_BLOCKS, MAX_FRAMES_LEN, MAX_HIDDEN, MAX_OBS, MAX_SEQUENCE,
    MAX_STEPS, MAX_TOKENS, MAX_WIDTH, SCHEDULE_ENTRY_LEN,
};
use crate::blob::{row_len, ACT_ENTRY_LEN, OBS_ENTRY_LEN};

/// The shapes of a diffusion student.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DiffusionDims {
    /// Token width `D`.
    pub width: usize,
    /// Transformer blocks.
    pub blocks: usize,
    /// Attention heads (`D` a multiple of it).
    pub heads: usize,
    /// Feed-forward width of each block.
    pub hidden: usize,
    /// Observation frames `T_o`.
    pub obs_frames: usize,
    /// Predicted actions `T_p`.
    pub horizon: usize,
    /// Observation width `O` of one frame.
    pub n_obs: usize,
    /// Action width `A`.
    pub n_act: usize,
    /// Diffusion steps `K`.
    pub steps: usize,
}

impl DiffusionDims {
    /// Tokens per denoiser pass: the step token, `T_o` observation tokens, `T_p` action tokens.
    #[must_use]
    pub const fn tokens(&self) -> usize {
        1 + self.obs_frames + self.horizon
    }

    /// Whether every dimension is inside this runtime's limits (the `MAX_*` constants), and the
    /// width a multiple of the heads. Returns the name of the first offending field.
    pub fn check(&self) -> Result<(), &'static str> {
        let ok = |v: usize, max: usize| v >= 1 && v <= max;
        if !ok(self.width, MAX_WIDTH) || self.width < 2 {
            return Err("width");
        }
        if !ok(self.blocks, MAX_BLOCKS) {
            return Err("blocks");
        }
        if self.heads == 0 || !self.width.is_multiple_of(self.heads) {
            return Err("heads");
        }
        if !ok(self.hidden, MAX_HIDDEN) {
            return Err("hidden");
        }
        if !ok(self.obs_frames, MAX_TOKENS) || !ok(self.horizon, MAX_TOKENS) {
            return Err("obs_frames / horizon");
        }
        if self.tokens() > MAX_TOKENS {
            return Err("tokens");
        }
        if !ok(self.n_obs, MAX_OBS) || self.obs_frames * self.n_obs > MAX_FRAMES_LEN {
            return Err("n_obs");
        }
        if !ok(self.n_act, MAX_ACT) || self.horizon * self.n_act > MAX_SEQUENCE {
            return Err("n_act");
        }
        if !ok(self.steps, MAX_STEPS) {
            return Err("steps");
        }
        Ok(())
    }
}

/// Where one dense layer's arrays start (byte offsets from the start of the blob).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DenseLayout {
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// `n_out × row_len(n_in)` int8 weights in the MLP blob's row groups
    /// ([`crate::blob::weight_index`]), zero padded.
    pub weights: usize,
    /// `n_out` little-endian f32 weight scales (`W[o][i] ≈ q[o][i] · scale[o]`).
    pub scale: usize,
    /// `n_out` little-endian f32 biases.
    pub bias: usize,
    /// One past the last byte.
    pub end: usize,
}

impl DenseLayout {
    const fn at(start: usize, n_in: usize, n_out: usize) -> Self {
        let weights = start;
        let scale = weights + n_out * row_len(n_in);
        let bias = scale + 4 * n_out;
        DenseLayout {
            n_in,
            n_out,
            weights,
            scale,
            bias,
            end: bias + 4 * n_out,
        }
    }
}

/// One transformer block's sections: `h += O(attn(LN₁ h))`, `h += FC₂(ELU(FC₁(LN₂ h)))`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BlockLayout {
    /// LN₁ γ then β (`2·D` f32).
    pub ln1: usize,
    /// Query projection `D → D`.
    pub q: DenseLayout,
    /// Key projection.
    pub k: DenseLayout,
    /// Value projection.
    pub v: DenseLayout,
    /// Output projection.
    pub o: DenseLayout,
    /// LN₂ γ then β.
    pub ln2: usize,
    /// `D → hidden`.
    pub fc1: DenseLayout,
    /// `hidden → D`.
    pub fc2: DenseLayout,
}

/// Section offsets of a whole diffusion blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DiffusionLayout {
    /// The shapes.
    pub dims: DiffusionDims,
    /// Observation channels: `O` entries of (mean, std, valid min, valid max), f32.
    pub obs: usize,
    /// Action channels: `A` entries of (scale, offset, joint min, joint max), f32.
    pub act: usize,
    /// The reverse-step coefficients: `K` entries of [`super::SCHEDULE_ENTRY_LEN`] bytes.
    pub schedule: usize,
    /// The step tokens `W_k·emb(k) + b_k + pos₀`, `K × D` f32 (step `k` at row `k`).
    pub step_tokens: usize,
    /// Position embeddings of the observation and action tokens, `(T_o + T_p) × D` f32.
    pub positions: usize,
    /// Observation embedding `O → D`.
    pub obs_in: DenseLayout,
    /// Action embedding `A → D`.
    pub act_in: DenseLayout,
    /// The blocks (only the first `dims.blocks` are meaningful).
    pub blocks: [BlockLayout; MAX_BLOCKS],
    /// The final LayerNorm, γ then β.
    pub ln: usize,
    /// Output head `D → A`.
    pub head: DenseLayout,
    /// Start of the CRC-32 (the number of checksummed bytes).
    pub crc: usize,
    /// Total length.
    pub total: usize,
}

impl DiffusionLayout {
    /// The layout of a blob of these shapes.
    ///
    /// # Errors
    /// The name of the first dimension outside the limits ([`DiffusionDims::check`]).
    pub fn new(dims: DiffusionDims) -> Result<Self, &'static str> {
        dims.check()?;
        let d = dims.width;
        let obs = DIFFUSION_HEADER_LEN;
        let act = obs + dims.n_obs * OBS_ENTRY_LEN;
        let schedule = act + dims.n_act * ACT_ENTRY_LEN;
        let step_tokens = schedule + dims.steps * SCHEDULE_ENTRY_LEN;
        let positions = step_tokens + 4 * dims.steps * d;
        let obs_in = DenseLayout::at(
            positions + 4 * (dims.obs_frames + dims.horizon) * d,
            dims.n_obs,
            d,
        );
        let act_in = DenseLayout::at(obs_in.end, dims.n_act, d);
        let mut at = act_in.end;
        let mut blocks = [BlockLayout::default(); MAX_BLOCKS];
        for b in blocks.iter_mut().take(dims.blocks) {
            let ln1 = at;
            let q = DenseLayout::at(ln1 + 8 * d, d, d);
            let k = DenseLayout::at(q.end, d, d);
            let v = DenseLayout::at(k.end, d, d);
            let o = DenseLayout::at(v.end, d, d);
            let ln2 = o.end;
            let fc1 = DenseLayout::at(ln2 + 8 * d, d, dims.hidden);
            let fc2 = DenseLayout::at(fc1.end, dims.hidden, d);
            *b = BlockLayout {
                ln1,
                q,
                k,
                v,
                o,
                ln2,
                fc1,
                fc2,
            };
            at = fc2.end;
        }
        let ln = at;
        let head = DenseLayout::at(ln + 8 * d, d, dims.n_act);
        let crc = head.end;
        Ok(DiffusionLayout {
            dims,
            obs,
            act,
            schedule,
            step_tokens,
            positions,
            obs_in,
            act_in,
            blocks,
            ln,
            head,
            crc,
            total: crc + 4,
        })
    }

    /// Every dense layer, in the order of the blob.
    pub fn dense_layers(&self) -> impl Iterator<Item = DenseLayout> + '_ {
        let blocks = self.blocks[..self.dims.blocks]
            .iter()
            .flat_map(|b| [b.q, b.k, b.v, b.o, b.fc1, b.fc2]);
        [self.obs_in, self.act_in]
            .into_iter()
            .chain(blocks)
            .chain(core::iter::once(self.head))
    }
}
