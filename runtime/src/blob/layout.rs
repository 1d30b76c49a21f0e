//! Offsets of every section of a blob, computed from the network shape alone.

use super::{
    BlobError, ACT_ENTRY_LEN, HEADER_LEN, LAYER_ENTRY_LEN, LUT_LEN, MAX_DIM, MAX_LAYERS,
    OBS_ENTRY_LEN, ROW_ALIGN, ROW_GROUP, TAIL_ALIGN,
};

/// Activation stride for a width `n`: `n` rounded up to [`ROW_ALIGN`]. Layer inputs are held
/// zero-padded to this length, so a kernel may load whole 64-byte pieces of them.
#[must_use]
pub const fn row_stride(n: usize) -> usize {
    n.div_ceil(ROW_ALIGN) * ROW_ALIGN
}

/// Bytes per stored weight row for an input width `n_in`: `n_in / 64` full 64-byte pieces and
/// a last piece of `n_in % 64` weights rounded up to [`TAIL_ALIGN`] (absent when `n_in` is a
/// multiple of 64). 300 inputs: 4 · 64 + 44 = 300 bytes (format version 2 stored 320).
#[must_use]
pub const fn row_len(n_in: usize) -> usize {
    let full = n_in / ROW_ALIGN * ROW_ALIGN;
    full + (n_in - full).div_ceil(TAIL_ALIGN) * TAIL_ALIGN
}

/// Byte index of weight `W[o][i]` within a layer's weight section (`n_out` rows of
/// [`row_len`]`(n_in)` bytes, `o < n_out`, `i < row_len(n_in)`).
///
/// Rows are stored in groups of [`ROW_GROUP`]: group `g` holds rows `8g .. 8g + r_g` with
/// `r_g = min(8, n_out - 8g)` and starts at byte `8g · row_len`; inside it the full 64-byte
/// pieces go piece column by piece column, row by row (`[i / 64][o % 8][i % 64]`), then the rows'
/// last pieces one after the other (`[o % 8][i % 64]`, each `row_len % 64` bytes), so the group is
/// read as one sequential stream by a kernel that computes its `r_g` outputs together.
#[must_use]
pub const fn weight_index(n_in: usize, n_out: usize, o: usize, i: usize) -> usize {
    let len = row_len(n_in);
    let full = n_in / ROW_ALIGN * ROW_ALIGN;
    let g = o / ROW_GROUP;
    let first = g * ROW_GROUP;
    let left = n_out.saturating_sub(first);
    let rows = if left < ROW_GROUP { left } else { ROW_GROUP };
    let r = o - first;
    let group = first * len;
    if i < full {
        group + (i / ROW_ALIGN) * ROW_ALIGN * rows + r * ROW_ALIGN + i % ROW_ALIGN
    } else {
        group + full * rows + r * (len - full) + (i - full)
    }
}

/// Where one layer's sections start (byte offsets from the start of the blob).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LayerLayout {
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// Activation stride of the input ([`row_stride`]`(n_in)`): bytes of input a kernel reads.
    pub stride: usize,
    /// Bytes per stored weight row ([`row_len`]`(n_in)`).
    pub row_len: usize,
    /// `n_out × row_len` int8 weights in row groups ([`weight_index`]), zero padded.
    pub weights: usize,
    /// `n_out` little-endian int32 biases.
    pub bias: usize,
    /// `n_out` little-endian int32 requantisation multipliers.
    pub multiplier: usize,
    /// `n_out` requantisation shifts, one byte each.
    pub shift: usize,
    /// 256-entry int8 activation LUT (hidden layers only; equals `end` for the output layer).
    pub lut: usize,
    /// One past the layer's last byte.
    pub end: usize,
}

/// Section offsets of a whole blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Observation width.
    pub n_obs: usize,
    /// Action width.
    pub n_act: usize,
    /// Number of dense layers.
    pub n_layers: usize,
    /// Start of the layer table.
    pub layer_table: usize,
    /// Start of the observation section.
    pub obs: usize,
    /// Per-layer offsets (only the first `n_layers` are meaningful).
    pub layers: [LayerLayout; MAX_LAYERS],
    /// Start of the action section.
    pub act: usize,
    /// Start of the CRC-32 (also the number of checksummed bytes).
    pub crc: usize,
    /// Total blob length.
    pub total: usize,
}

impl Layout {
    /// Compute the layout for `dims` = `[n_obs, h1, …, n_act]` (`n_layers + 1` widths).
    ///
    /// # Errors
    /// [`BlobError::BadShape`] when there are no layers, too many, or a width is 0 or above
    /// [`MAX_DIM`].
    pub fn new(dims: &[usize]) -> Result<Self, BlobError> {
        let n_layers = dims.len().wrapping_sub(1);
        if dims.len() < 2 || n_layers > MAX_LAYERS {
            return Err(BlobError::BadShape);
        }
        if dims.iter().any(|&d| d == 0 || d > MAX_DIM) {
            return Err(BlobError::BadShape);
        }
        let layer_table = HEADER_LEN;
        let obs = layer_table + n_layers * LAYER_ENTRY_LEN;
        let mut at = obs + dims[0] * OBS_ENTRY_LEN;
        let mut layers = [LayerLayout::default(); MAX_LAYERS];
        for (l, layer) in layers.iter_mut().enumerate().take(n_layers) {
            let (n_in, n_out) = (dims[l], dims[l + 1]);
            let row_len = row_len(n_in);
            let weights = at;
            let bias = weights + n_out * row_len;
            let multiplier = bias + n_out * 4;
            let shift = multiplier + n_out * 4;
            let lut = shift + n_out;
            let end = if l + 1 < n_layers { lut + LUT_LEN } else { lut };
            *layer = LayerLayout {
                n_in,
                n_out,
                stride: row_stride(n_in),
                row_len,
                weights,
                bias,
                multiplier,
                shift,
                lut,
                end,
            };
            at = end;
        }
        let act = at;
        let crc = act + dims[n_layers] * ACT_ENTRY_LEN;
        Ok(Layout {
            n_obs: dims[0],
            n_act: dims[n_layers],
            n_layers,
            layer_table,
            obs,
            layers,
            act,
            crc,
            total: crc + 4,
        })
    }

    /// Widest layer input or output, rounded up to [`ROW_ALIGN`] (the activation scratch a
    /// controller needs).
    #[must_use]
    pub fn max_width(&self) -> usize {
        let mut w = row_stride(self.n_obs);
        for l in &self.layers[..self.n_layers] {
            w = w.max(row_stride(l.n_out));
        }
        w
    }
}
