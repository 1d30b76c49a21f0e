//! Offsets of every section of a blob, computed from the network shape alone.

use super::{
    BlobError, ACT_ENTRY_LEN, HEADER_LEN, LAYER_ENTRY_LEN, LUT_LEN, MAX_DIM, MAX_LAYERS,
    OBS_ENTRY_LEN, REQUANT_ENTRY_LEN, ROW_ALIGN, ROW_GROUP,
};

/// Bytes per stored weight row for an input width `n_in` (rounded up to [`ROW_ALIGN`]).
#[must_use]
pub const fn row_stride(n_in: usize) -> usize {
    n_in.div_ceil(ROW_ALIGN) * ROW_ALIGN
}

/// Byte index of weight `W[o][i]` within a layer's weight section (`n_out` rows of `stride`
/// bytes, `o < n_out`, `i < stride`).
///
/// Rows are stored in groups of [`ROW_GROUP`]: group `g` holds rows `8g .. 8g + r_g` with
/// `r_g = min(8, n_out - 8g)` and starts at byte `8g · stride`; inside it the 64-byte pieces go
/// piece column by piece column, row by row (`[i / 64][o % 8][i % 64]`), so the group is read as
/// one sequential stream by a kernel that computes its `r_g` outputs together.
#[must_use]
pub const fn weight_index(n_out: usize, stride: usize, o: usize, i: usize) -> usize {
    let g = o / ROW_GROUP;
    let first = g * ROW_GROUP;
    let left = n_out.saturating_sub(first);
    let rows = if left < ROW_GROUP { left } else { ROW_GROUP };
    first * stride + (i / ROW_ALIGN) * ROW_ALIGN * rows + (o - first) * ROW_ALIGN + i % ROW_ALIGN
}

/// Where one layer's sections start (byte offsets from the start of the blob).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LayerLayout {
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// Bytes per weight row.
    pub stride: usize,
    /// `n_out × stride` int8 weights in row groups ([`weight_index`]), zero padded.
    pub weights: usize,
    /// `n_out` little-endian int32 biases.
    pub bias: usize,
    /// `n_out` (int32 multiplier, int32 shift) pairs.
    pub requant: usize,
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
            let stride = row_stride(n_in);
            let weights = at;
            let bias = weights + n_out * stride;
            let requant = bias + n_out * 4;
            let lut = requant + n_out * REQUANT_ENTRY_LEN;
            let end = if l + 1 < n_layers { lut + LUT_LEN } else { lut };
            *layer = LayerLayout {
                n_in,
                n_out,
                stride,
                weights,
                bias,
                requant,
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
