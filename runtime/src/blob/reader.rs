//! Zero-copy, fully validating policy blob reader.

use super::{
    weight_index, Activation, BlobError, Layout, Section, ACT_ENTRY_LEN, FORMAT_VERSION,
    HEADER_LEN, LAYER_ENTRY_LEN, LUT_LEN, MAGIC, MAX_ABS_BIAS, MAX_LAYERS, OBS_ENTRY_LEN, Q15_ONE,
    ROW_ALIGN, ROW_GROUP,
};
use crate::crc32::crc32;
use crate::fixed_point::Requant;
use crate::kernel::Epilogue;

#[inline(always)]
fn rd_u16(b: &[u8], at: usize) -> u16 {
    let mut v = [0u8; 2];
    v.copy_from_slice(&b[at..at + 2]);
    u16::from_le_bytes(v)
}

#[inline(always)]
fn rd_u32(b: &[u8], at: usize) -> u32 {
    let mut v = [0u8; 4];
    v.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(v)
}

#[inline(always)]
fn rd_i32(b: &[u8], at: usize) -> i32 {
    rd_u32(b, at) as i32
}

#[inline(always)]
fn rd_f32(b: &[u8], at: usize) -> f32 {
    f32::from_bits(rd_u32(b, at))
}

/// A validated policy blob borrowed from the caller's bytes (nothing is copied).
///
/// Every accessor reads little-endian values byte by byte, so the bytes may sit at any alignment.
#[derive(Clone, Copy, Debug)]
pub struct PolicyBlob<'a> {
    bytes: &'a [u8],
    layout: Layout,
    activations: [Activation; MAX_LAYERS],
}

/// One dense layer of a [`PolicyBlob`]: int8 weights, int32 biases, requantisation and LUT.
#[derive(Clone, Copy, Debug)]
pub struct LayerView<'a> {
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// Activation stride of the input (`n_in` rounded up to 64): the input buffer a kernel
    /// reads is this long, zero-padded after `n_in`.
    pub stride: usize,
    /// Bytes per stored weight row ([`row_len`](super::row_len)`(n_in)`; padding is zero).
    pub row_len: usize,
    /// Weights as raw bytes (`n_out × row_len`, each byte an `i8`) in groups of
    /// [`ROW_GROUP`](super::ROW_GROUP) interleaved rows ([`weight_index`]).
    pub weights: &'a [u8],
    bias: &'a [u8],
    multiplier: &'a [u8],
    shift: &'a [u8],
    lut: Option<&'a [u8; LUT_LEN]>,
    /// Activation the LUT implements (`Identity` for the output layer).
    pub activation: Activation,
}

impl<'a> LayerView<'a> {
    /// Weight `W[o][i]` (`o < n_out`, `i < row_len`, the bytes from `n_in` on being the zero
    /// padding; panics otherwise).
    #[inline(always)]
    #[must_use]
    pub fn weight(&self, o: usize, i: usize) -> i8 {
        assert!(
            o < self.n_out && i < self.row_len,
            "weight index out of range"
        );
        self.weights[weight_index(self.n_in, self.n_out, o, i)] as i8
    }

    /// Int32 bias of output `o` (in units of `input scale × weight scale of row o`).
    #[inline(always)]
    #[must_use]
    pub fn bias(&self, o: usize) -> i32 {
        rd_i32(self.bias, o * 4)
    }

    /// Requantisation of output `o` (accumulator → int8 pre-activation, or → Q15 action for the
    /// output layer).
    #[inline(always)]
    #[must_use]
    pub fn requant(&self, o: usize) -> Requant {
        Requant {
            multiplier: rd_i32(self.multiplier, o * 4),
            shift: u32::from(self.shift[o]),
        }
    }

    /// Activation LUT applied to an int8 pre-activation `q` (output layer: identity).
    #[inline(always)]
    #[must_use]
    pub fn activate(&self, q: i32) -> i8 {
        match self.lut {
            Some(lut) => lut[(q + 128) as u8 as usize] as i8,
            None => q as i8,
        }
    }

    /// The 256-entry activation table (`None` for the output layer): entry `q + 128` is the
    /// activation of the int8 pre-activation `q`.
    #[must_use]
    pub fn lut(&self) -> Option<&'a [u8; LUT_LEN]> {
        self.lut
    }

    /// Biases as raw little-endian bytes (`4 · n_out`).
    #[must_use]
    pub fn bias_bytes(&self) -> &'a [u8] {
        self.bias
    }

    /// Requantisation multipliers as raw little-endian int32 bytes (`4 · n_out`).
    #[must_use]
    pub fn multiplier_bytes(&self) -> &'a [u8] {
        self.multiplier
    }

    /// Requantisation shifts, one byte per output (`n_out`).
    #[must_use]
    pub fn shift_bytes(&self) -> &'a [u8] {
        self.shift
    }

    /// Everything after the dot products but the LUT: bias, requantisation and the clamp range
    /// (`[-128, 127]` for hidden layers, `[-32767, 32767]` Q15 for the output layer), as the
    /// kernels' [`VerifiedKernel::dense`](crate::VerifiedKernel::dense) take it.
    #[must_use]
    pub fn epilogue(&self) -> Epilogue<'a> {
        let (lo, hi) = if self.is_output() {
            (-Q15_ONE, Q15_ONE)
        } else {
            (-128, 127)
        };
        Epilogue {
            bias: self.bias,
            multiplier: self.multiplier,
            shift: self.shift,
            lo,
            hi,
        }
    }

    /// Whether this is the output layer (Q15 output, no LUT).
    #[must_use]
    pub fn is_output(&self) -> bool {
        self.lut.is_none()
    }
}

impl<'a> PolicyBlob<'a> {
    /// Validate `bytes` as a policy blob and borrow it.
    ///
    /// Checks, in order: header length, magic, version, header fields, layer table (widths chain
    /// from `n_obs` to `n_act`, known activations), total length, CRC-32, then every value:
    /// finite floats, ordered ranges, weights in `[-127, 127]` with zero padding, biases within
    /// ±2^30, valid requantisation, LUT entries in `[-127, 127]`.
    ///
    /// # Errors
    /// A [`BlobError`] naming the first problem found. Never panics, for any input.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, BlobError> {
        let got = bytes.len();
        if got < HEADER_LEN {
            return Err(BlobError::Truncated {
                needed: HEADER_LEN,
                got,
            });
        }
        if bytes[..8] != MAGIC {
            return Err(BlobError::BadMagic);
        }
        let version = rd_u16(bytes, 8);
        if version != FORMAT_VERSION {
            return Err(BlobError::UnsupportedVersion(version));
        }
        if rd_u16(bytes, 10) as usize != HEADER_LEN
            || rd_u16(bytes, 22) != 0
            || rd_u32(bytes, 24) != 0
            || rd_u32(bytes, 28) != 0
        {
            return Err(BlobError::BadHeader);
        }
        let total_field = rd_u32(bytes, 12) as usize;
        let n_obs = rd_u16(bytes, 16) as usize;
        let n_act = rd_u16(bytes, 18) as usize;
        let n_layers = rd_u16(bytes, 20) as usize;
        if n_layers == 0 || n_layers > MAX_LAYERS {
            return Err(BlobError::BadShape);
        }
        let table_end = HEADER_LEN + n_layers * LAYER_ENTRY_LEN;
        if got < table_end {
            return Err(BlobError::Truncated {
                needed: table_end,
                got,
            });
        }
        let mut dims = [0usize; MAX_LAYERS + 1];
        let mut activations = [Activation::Identity; MAX_LAYERS];
        dims[0] = n_obs;
        for l in 0..n_layers {
            let at = HEADER_LEN + l * LAYER_ENTRY_LEN;
            let (n_in, n_out) = (rd_u16(bytes, at) as usize, rd_u16(bytes, at + 2) as usize);
            if n_in != dims[l] {
                return Err(BlobError::LayerChainMismatch { layer: l as u8 });
            }
            dims[l + 1] = n_out;
            let act = Activation::from_code(bytes[at + 4]);
            match act {
                Some(a) if l + 1 < n_layers || a == Activation::Identity => activations[l] = a,
                _ => return Err(BlobError::BadActivation { layer: l as u8 }),
            }
            if bytes[at + 5..at + 8] != [0, 0, 0] {
                return Err(BlobError::BadHeader);
            }
        }
        if dims[n_layers] != n_act {
            return Err(BlobError::LayerChainMismatch {
                layer: (n_layers - 1) as u8,
            });
        }
        let layout = Layout::new(&dims[..=n_layers])?;
        if total_field != layout.total {
            return Err(BlobError::LengthMismatch {
                expected: layout.total,
                actual: total_field,
            });
        }
        if got < layout.total {
            return Err(BlobError::Truncated {
                needed: layout.total,
                got,
            });
        }
        if got > layout.total {
            return Err(BlobError::LengthMismatch {
                expected: layout.total,
                actual: got,
            });
        }
        let stored = rd_u32(bytes, layout.crc);
        let computed = crc32(&bytes[..layout.crc]);
        if stored != computed {
            return Err(BlobError::ChecksumMismatch { stored, computed });
        }
        let blob = PolicyBlob {
            bytes,
            layout,
            activations,
        };
        blob.validate_values()?;
        Ok(blob)
    }

    fn validate_values(&self) -> Result<(), BlobError> {
        let b = self.bytes;
        let l = &self.layout;
        for i in 0..l.n_obs {
            let at = l.obs + i * OBS_ENTRY_LEN;
            let v = [
                rd_f32(b, at),
                rd_f32(b, at + 4),
                rd_f32(b, at + 8),
                rd_f32(b, at + 12),
            ];
            if v.iter().any(|x| !x.is_finite()) {
                return Err(BlobError::NonFinite(Section::Observation));
            }
            if v[2] > v[3] {
                return Err(BlobError::BadRange(Section::Observation));
            }
        }
        for li in 0..l.n_layers {
            let layer = self.layer(li);
            let tag = li as u8;
            // Walk the row groups in storage order: the full 64-byte pieces hold weights only;
            // in each row's last piece (`row_len - full` bytes) the first `n_in - full` are
            // weights and the rest padding.
            let full = layer.n_in / ROW_ALIGN * ROW_ALIGN;
            let (tail, valid) = (layer.row_len - full, layer.n_in - full);
            for group in layer.weights.chunks(ROW_GROUP * layer.row_len) {
                let rows = group.len() / layer.row_len;
                let (pieces, tails) = group.split_at(full * rows);
                if pieces.contains(&0x80) {
                    return Err(BlobError::WeightOutOfRange { layer: tag });
                }
                for piece in tails.chunks_exact(tail.max(1)) {
                    if piece[..valid].contains(&0x80) {
                        return Err(BlobError::WeightOutOfRange { layer: tag });
                    }
                    if piece[valid..].iter().any(|&p| p != 0) {
                        return Err(BlobError::NonZeroPadding { layer: tag });
                    }
                }
            }
            for o in 0..layer.n_out {
                if layer.bias(o).unsigned_abs() > MAX_ABS_BIAS as u32 {
                    return Err(BlobError::BiasOutOfRange { layer: tag });
                }
                let r = layer.requant(o);
                if r.multiplier < 0 || !(Requant::MIN_SHIFT..=Requant::MAX_SHIFT).contains(&r.shift)
                {
                    return Err(BlobError::BadRequant { layer: tag });
                }
            }
            if let Some(lut) = layer.lut {
                if lut.contains(&0x80) {
                    return Err(BlobError::LutOutOfRange { layer: tag });
                }
            }
        }
        for j in 0..l.n_act {
            let at = l.act + j * ACT_ENTRY_LEN;
            let v = [
                rd_f32(b, at),
                rd_f32(b, at + 4),
                rd_f32(b, at + 8),
                rd_f32(b, at + 12),
            ];
            if v.iter().any(|x| !x.is_finite()) {
                return Err(BlobError::NonFinite(Section::Action));
            }
            if v[2] > v[3] {
                return Err(BlobError::BadRange(Section::Action));
            }
        }
        Ok(())
    }

    /// The blob's bytes.
    #[must_use]
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// Section offsets.
    #[must_use]
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Observation width (floats per observation).
    #[must_use]
    pub fn n_obs(&self) -> usize {
        self.layout.n_obs
    }

    /// Action width (joint targets per command).
    #[must_use]
    pub fn n_act(&self) -> usize {
        self.layout.n_act
    }

    /// Number of dense layers.
    #[must_use]
    pub fn n_layers(&self) -> usize {
        self.layout.n_layers
    }

    /// Activation scratch (bytes per buffer) needed to run this network.
    #[must_use]
    pub fn max_width(&self) -> usize {
        self.layout.max_width()
    }

    /// The stored CRC-32.
    #[must_use]
    pub fn crc(&self) -> u32 {
        rd_u32(self.bytes, self.layout.crc)
    }

    /// Layer `i` (`i < n_layers()`, panics otherwise).
    #[must_use]
    pub fn layer(&self, i: usize) -> LayerView<'a> {
        assert!(i < self.layout.n_layers, "layer index out of range");
        let ll = self.layout.layers[i];
        let b = self.bytes;
        LayerView {
            n_in: ll.n_in,
            n_out: ll.n_out,
            stride: ll.stride,
            row_len: ll.row_len,
            weights: &b[ll.weights..ll.bias],
            bias: &b[ll.bias..ll.multiplier],
            multiplier: &b[ll.multiplier..ll.shift],
            shift: &b[ll.shift..ll.lut],
            lut: if ll.end > ll.lut {
                b[ll.lut..ll.lut + LUT_LEN].try_into().ok()
            } else {
                None
            },
            activation: self.activations[i],
        }
    }

    /// Input quantiser of observation `i`: `q = round(x · mul + off)` saturated to ±127
    /// (the normaliser `(x - mean) / std` folded with the input scale). Returns `(mul, off)`.
    #[inline(always)]
    #[must_use]
    pub fn input_quant(&self, i: usize) -> (f32, f32) {
        let at = self.layout.obs + i * OBS_ENTRY_LEN;
        (rd_f32(self.bytes, at), rd_f32(self.bytes, at + 4))
    }

    /// The observation section as raw bytes (`16 · n_obs`: in_mul, in_off, min, max as LE f32).
    #[must_use]
    pub fn observation_bytes(&self) -> &'a [u8] {
        let at = self.layout.obs;
        &self.bytes[at..at + self.layout.n_obs * OBS_ENTRY_LEN]
    }

    /// Accepted range `(min, max)` of raw observation `i`; values outside are rejected.
    #[inline(always)]
    #[must_use]
    pub fn obs_range(&self, i: usize) -> (f32, f32) {
        let at = self.layout.obs + i * OBS_ENTRY_LEN + 8;
        (rd_f32(self.bytes, at), rd_f32(self.bytes, at + 4))
    }

    /// Action scaling of joint `j`: `target = offset + scale · a`, `a ∈ [-1, 1]`.
    /// Returns `(scale, offset)` in joint units (rad or m).
    #[inline(always)]
    #[must_use]
    pub fn action_scaling(&self, j: usize) -> (f32, f32) {
        let at = self.layout.act + j * ACT_ENTRY_LEN;
        (rd_f32(self.bytes, at), rd_f32(self.bytes, at + 4))
    }

    /// Joint position limits `(min, max)` of joint `j` the policy was trained with (rad or m).
    #[inline(always)]
    #[must_use]
    pub fn joint_limits(&self, j: usize) -> (f32, f32) {
        let at = self.layout.act + j * ACT_ENTRY_LEN + 8;
        (rd_f32(self.bytes, at), rd_f32(self.bytes, at + 4))
    }
}
