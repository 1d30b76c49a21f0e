//! The zero-copy, validating reader of diffusion blobs.

use super::layout::{DenseLayout, DiffusionDims, DiffusionLayout};
use super::math::rd_f32;
use super::{DIFFUSION_HEADER_LEN, DIFFUSION_MAGIC, DIFFUSION_VERSION, SCHEDULE_ENTRY_LEN};
use crate::blob::{row_len, weight_index, ACT_ENTRY_LEN, OBS_ENTRY_LEN};
use crate::crc32::crc32;

/// Why a diffusion blob was rejected (reader) or could not be written (writer). Fields are named
/// as in `docs/policy-format.md`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum DiffusionBlobError {
    /// Fewer bytes than the header, or than the header's dimensions imply.
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The first 8 bytes are not `UDXDIFFN` (an MLP blob starts `UDXPOLCY`).
    BadMagic,
    /// A version this runtime does not read.
    UnsupportedVersion(u16),
    /// A header field (named) is not what this version requires.
    BadHeader(&'static str),
    /// A dimension (named) outside this runtime's limits.
    BadShape(&'static str),
    /// The length field or the byte count disagrees with the dimensions.
    LengthMismatch {
        /// Size implied by the dimensions.
        expected: usize,
        /// Size found.
        actual: usize,
    },
    /// The stored CRC-32 does not match.
    ChecksumMismatch {
        /// Stored.
        stored: u32,
        /// Computed over the rest.
        computed: u32,
    },
    /// A value of a section (named) is non-finite or outside its range, at entry `index`.
    BadValue {
        /// The section: `obs`, `act`, `schedule`, `step_tokens`, `positions`, `layer_norm`,
        /// `scale` or `bias`.
        section: &'static str,
        /// Entry index within the section (for a dense layer's arrays: the layer index in the
        /// blob's order times 65536 plus the output row).
        index: usize,
    },
    /// A weight equal to −128 in dense layer `layer` (blob order: obs_in, act_in, the blocks' q, k,
    /// v, o, fc1, fc2, head).
    WeightOutOfRange {
        /// Dense layer index.
        layer: u8,
    },
    /// A non-zero padding byte in dense layer `layer`'s rows.
    NonZeroPadding {
        /// Dense layer index.
        layer: u8,
    },
    /// Writer: the output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// Writer: a slice of the spec (named) has the wrong length or a non-finite value.
    SpecMismatch(&'static str),
}

impl core::fmt::Display for DiffusionBlobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Truncated { needed, got } => {
                write!(
                    f,
                    "diffusion blob truncated: need {needed} bytes, got {got}"
                )
            }
            Self::BadMagic => write!(f, "not a diffusion blob (magic is not UDXDIFFN)"),
            Self::UnsupportedVersion(v) => write!(
                f,
                "diffusion blob version {v}, this runtime reads version {DIFFUSION_VERSION}"
            ),
            Self::BadHeader(field) => write!(f, "diffusion blob header field `{field}` is invalid"),
            Self::BadShape(field) => {
                write!(
                    f,
                    "diffusion blob dimension `{field}` is outside the runtime's limits"
                )
            }
            Self::LengthMismatch { expected, actual } => write!(
                f,
                "diffusion blob is {actual} bytes, its dimensions imply {expected}"
            ),
            Self::ChecksumMismatch { stored, computed } => write!(
                f,
                "diffusion blob crc32 mismatch: stored {stored:#010x}, computed {computed:#010x}"
            ),
            Self::BadValue { section, index } => write!(
                f,
                "diffusion blob section `{section}`: entry {index} is non-finite or out of range"
            ),
            Self::WeightOutOfRange { layer } => {
                write!(f, "diffusion blob dense layer {layer}: a weight is -128")
            }
            Self::NonZeroPadding { layer } => {
                write!(
                    f,
                    "diffusion blob dense layer {layer}: non-zero row padding"
                )
            }
            Self::BufferTooSmall { needed } => write!(f, "output buffer needs {needed} bytes"),
            Self::SpecMismatch(field) => {
                write!(
                    f,
                    "diffusion spec field `{field}` has the wrong length or a non-finite value"
                )
            }
        }
    }
}

#[inline(always)]
fn rd_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

#[inline(always)]
fn rd_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// One dense layer of a [`DiffusionBlob`]: `y[o] = Σ_i q[o][i]·x_q[i] · (s_x · scale[o]) + bias[o]`.
#[derive(Clone, Copy, Debug)]
pub struct DenseView<'a> {
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// The int8 weights as raw bytes, in the MLP blob's row groups.
    pub weights: &'a [u8],
    scale: &'a [u8],
    bias: &'a [u8],
}

impl DenseView<'_> {
    /// The weight scale of output `o`.
    #[inline(always)]
    #[must_use]
    pub fn scale(&self, o: usize) -> f32 {
        rd_f32(self.scale, 4 * o)
    }

    /// The bias of output `o`.
    #[inline(always)]
    #[must_use]
    pub fn bias(&self, o: usize) -> f32 {
        rd_f32(self.bias, 4 * o)
    }

    /// The weight scales and biases of outputs `o0 .. o0 + scale.len()` into `scale` and `bias`
    /// (the same length; panics past `n_out`).
    pub(crate) fn scales_and_biases(&self, o0: usize, scale: &mut [f32], bias: &mut [f32]) {
        let r = scale.len();
        let rows = |b: &[u8], dst: &mut [f32]| {
            for (d, c) in dst.iter_mut().zip(b[4 * o0..4 * (o0 + r)].chunks_exact(4)) {
                *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            }
        };
        rows(self.scale, scale);
        rows(self.bias, &mut bias[..r]);
    }

    /// Weight `q[o][i]` (`i < n_in`).
    #[must_use]
    pub fn weight(&self, o: usize, i: usize) -> i8 {
        self.weights[weight_index(self.n_in, self.n_out, o, i)] as i8
    }
}

/// A validated diffusion blob borrowed from the caller's bytes.
#[derive(Clone, Copy)]
pub struct DiffusionBlob<'a> {
    bytes: &'a [u8],
    layout: DiffusionLayout,
    ln_eps: f32,
    obs_clip: f32,
    sample_clip: f32,
}

impl core::fmt::Debug for DiffusionBlob<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DiffusionBlob")
            .field("dims", &self.layout.dims)
            .field("bytes", &self.bytes.len())
            .finish()
    }
}

fn all_finite(b: &[u8], section: &'static str) -> Result<(), DiffusionBlobError> {
    for (index, c) in b.chunks_exact(4).enumerate() {
        if !f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_finite() {
            return Err(DiffusionBlobError::BadValue { section, index });
        }
    }
    Ok(())
}

impl<'a> DiffusionBlob<'a> {
    /// Validates `bytes` completely (header, dimensions, length, CRC-32, every float finite and
    /// in range, every weight in `[−127, 127]` with zero padding); nothing is copied.
    ///
    /// # Errors
    /// The first [`DiffusionBlobError`] found.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, DiffusionBlobError> {
        use DiffusionBlobError as E;
        if bytes.len() < DIFFUSION_HEADER_LEN {
            return Err(E::Truncated {
                needed: DIFFUSION_HEADER_LEN,
                got: bytes.len(),
            });
        }
        if bytes[..8] != DIFFUSION_MAGIC {
            return Err(E::BadMagic);
        }
        let version = rd_u16(bytes, 8);
        if version != DIFFUSION_VERSION {
            return Err(E::UnsupportedVersion(version));
        }
        if rd_u16(bytes, 10) as usize != DIFFUSION_HEADER_LEN {
            return Err(E::BadHeader("header_len"));
        }
        if rd_u16(bytes, 30) != 0 || bytes[44..DIFFUSION_HEADER_LEN].iter().any(|&b| b != 0) {
            return Err(E::BadHeader("reserved"));
        }
        let dims = DiffusionDims {
            width: rd_u16(bytes, 16) as usize,
            hidden: rd_u16(bytes, 18) as usize,
            blocks: bytes[20] as usize,
            heads: bytes[21] as usize,
            obs_frames: bytes[22] as usize,
            horizon: bytes[23] as usize,
            n_obs: rd_u16(bytes, 24) as usize,
            n_act: rd_u16(bytes, 26) as usize,
            steps: rd_u16(bytes, 28) as usize,
        };
        let layout = DiffusionLayout::new(dims).map_err(E::BadShape)?;
        let declared = rd_u32(bytes, 12) as usize;
        if declared != layout.total {
            return Err(E::LengthMismatch {
                expected: layout.total,
                actual: declared,
            });
        }
        if bytes.len() < layout.total {
            return Err(E::Truncated {
                needed: layout.total,
                got: bytes.len(),
            });
        }
        if bytes.len() != layout.total {
            return Err(E::LengthMismatch {
                expected: layout.total,
                actual: bytes.len(),
            });
        }
        let stored = rd_u32(bytes, layout.crc);
        let computed = crc32(&bytes[..layout.crc]);
        if stored != computed {
            return Err(E::ChecksumMismatch { stored, computed });
        }
        let (ln_eps, obs_clip, sample_clip) =
            (rd_f32(bytes, 32), rd_f32(bytes, 36), rd_f32(bytes, 40));
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !positive(ln_eps) {
            return Err(E::BadHeader("ln_eps"));
        }
        if !positive(obs_clip) {
            return Err(E::BadHeader("obs_clip"));
        }
        if !positive(sample_clip) {
            return Err(E::BadHeader("sample_clip"));
        }
        let blob = DiffusionBlob {
            bytes,
            layout,
            ln_eps,
            obs_clip,
            sample_clip,
        };
        blob.validate_values()?;
        Ok(blob)
    }

    fn validate_values(&self) -> Result<(), DiffusionBlobError> {
        use DiffusionBlobError as E;
        let (b, l, d) = (self.bytes, &self.layout, self.layout.dims);
        for i in 0..d.n_obs {
            let (mean, std, lo, hi) = self.obs_channel(i);
            let ok = mean.is_finite() && std.is_finite() && std > 0.0 && lo.is_finite();
            if !(ok && hi.is_finite() && lo <= hi) {
                return Err(E::BadValue {
                    section: "obs",
                    index: i,
                });
            }
        }
        for j in 0..d.n_act {
            let (scale, offset, lo, hi) = self.act_channel(j);
            let finite = [scale, offset, lo, hi].iter().all(|x| x.is_finite());
            if !(finite && lo <= hi) {
                return Err(E::BadValue {
                    section: "act",
                    index: j,
                });
            }
        }
        for k in 0..d.steps {
            let at = l.schedule + k * SCHEDULE_ENTRY_LEN;
            // √ᾱ, √(1−ᾱ), c0, c1 and σ of a DDPM all lie in [0, 1] (√ᾱ > 0).
            let v = [0, 4, 8, 12, 16].map(|o| rd_f32(b, at + o));
            if !(v.iter().all(|x| (0.0..=1.0).contains(x)) && v[0] > 0.0) {
                return Err(E::BadValue {
                    section: "schedule",
                    index: k,
                });
            }
        }
        all_finite(&b[l.step_tokens..l.positions], "step_tokens")?;
        all_finite(&b[l.positions..l.obs_in.weights], "positions")?;
        let ln_len = 8 * d.width;
        for blk in &l.blocks[..d.blocks] {
            all_finite(&b[blk.ln1..blk.ln1 + ln_len], "layer_norm")?;
            all_finite(&b[blk.ln2..blk.ln2 + ln_len], "layer_norm")?;
        }
        all_finite(&b[l.ln..l.ln + ln_len], "layer_norm")?;
        for (i, dense) in l.dense_layers().enumerate() {
            let layer = i as u8;
            let len = row_len(dense.n_in);
            for o in 0..dense.n_out {
                for c in 0..len {
                    let w = b[dense.weights + weight_index(dense.n_in, dense.n_out, o, c)];
                    if c >= dense.n_in && w != 0 {
                        return Err(E::NonZeroPadding { layer });
                    }
                    if w == 0x80 {
                        return Err(E::WeightOutOfRange { layer });
                    }
                }
                let s = rd_f32(b, dense.scale + 4 * o);
                if !(s.is_finite() && s >= 0.0) {
                    return Err(E::BadValue {
                        section: "scale",
                        index: (i << 16) | o,
                    });
                }
                if !rd_f32(b, dense.bias + 4 * o).is_finite() {
                    return Err(E::BadValue {
                        section: "bias",
                        index: (i << 16) | o,
                    });
                }
            }
        }
        Ok(())
    }

    /// The shapes.
    #[must_use]
    pub fn dims(&self) -> DiffusionDims {
        self.layout.dims
    }

    /// The section offsets.
    #[must_use]
    pub fn layout(&self) -> &DiffusionLayout {
        &self.layout
    }

    /// The raw bytes.
    #[must_use]
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// LayerNorm's `eps`.
    #[must_use]
    pub fn ln_eps(&self) -> f32 {
        self.ln_eps
    }

    /// Normalised observations are clipped to `±obs_clip`.
    #[must_use]
    pub fn obs_clip(&self) -> f32 {
        self.obs_clip
    }

    /// Every predicted `x̂₀` is clipped to `±sample_clip` (1: actions live in `[−1, 1]`).
    #[must_use]
    pub fn sample_clip(&self) -> f32 {
        self.sample_clip
    }

    /// Observation channel `i`: (mean, std, valid min, valid max).
    #[must_use]
    pub fn obs_channel(&self, i: usize) -> (f32, f32, f32, f32) {
        self.four(self.layout.obs + i * OBS_ENTRY_LEN)
    }

    /// The four consecutive f32 of an observation or action entry at byte `at`.
    fn four(&self, at: usize) -> (f32, f32, f32, f32) {
        let b = self.bytes;
        (
            rd_f32(b, at),
            rd_f32(b, at + 4),
            rd_f32(b, at + 8),
            rd_f32(b, at + 12),
        )
    }

    /// Action channel `j`: (scale, offset, joint min, joint max): `target = offset + scale · a`.
    #[must_use]
    pub fn act_channel(&self, j: usize) -> (f32, f32, f32, f32) {
        self.four(self.layout.act + j * ACT_ENTRY_LEN)
    }

    /// Reverse-step coefficients of step `k`: `[√ᾱ_k, √(1−ᾱ_k), c0_k, c1_k, σ_k]`.
    #[must_use]
    pub fn schedule(&self, k: usize) -> [f32; 5] {
        let at = self.layout.schedule + k * SCHEDULE_ENTRY_LEN;
        [0, 4, 8, 12, 16].map(|o| rd_f32(self.bytes, at + o))
    }

    /// Element `c` of step `k`'s token.
    #[inline(always)]
    #[must_use]
    pub fn step_token(&self, k: usize, c: usize) -> f32 {
        rd_f32(
            self.bytes,
            self.layout.step_tokens + 4 * (k * self.layout.dims.width + c),
        )
    }

    /// Element `c` of the position embedding of token `1 + i` (observation tokens first).
    #[inline(always)]
    #[must_use]
    pub fn position(&self, i: usize, c: usize) -> f32 {
        rd_f32(
            self.bytes,
            self.layout.positions + 4 * (i * self.layout.dims.width + c),
        )
    }

    /// The γ-then-β bytes of a LayerNorm at byte offset `at` (a layout's `ln1`, `ln2` or `ln`).
    #[must_use]
    pub fn layer_norm(&self, at: usize) -> &'a [u8] {
        &self.bytes[at..at + 8 * self.layout.dims.width]
    }

    /// A dense layer's view.
    #[must_use]
    pub fn dense(&self, l: &DenseLayout) -> DenseView<'a> {
        DenseView {
            n_in: l.n_in,
            n_out: l.n_out,
            weights: &self.bytes[l.weights..l.scale],
            scale: &self.bytes[l.scale..l.bias],
            bias: &self.bytes[l.bias..l.end],
        }
    }
}
