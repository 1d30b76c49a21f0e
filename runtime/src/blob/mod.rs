//! The versioned, checksummed policy blob: byte layout, zero-copy reader and the exporter.
//!
//! The byte-level format is documented in `docs/policy-format.md`; [`layout::Layout`] is the
//! single place that computes where each section starts, shared by reader and writer.

mod error;
mod layout;
mod reader;
mod writer;

pub use error::{BlobError, Section};
pub use layout::{row_len, row_stride, weight_index, LayerLayout, Layout};
pub use reader::{LayerView, PolicyBlob};
pub use writer::{write_blob, BlobSpec, LayerSpec};

/// First 8 bytes of every policy blob.
pub const MAGIC: [u8; 8] = *b"UDXPOLCY";
/// Format version written by [`write_blob`] and the only one [`PolicyBlob::parse`] accepts
/// (older versions get [`BlobError::UnsupportedVersion`]).
///
/// Version 3 stores each weight row's last, partial piece only [`TAIL_ALIGN`]-rounded instead of
/// padded to 64 bytes ([`row_len`]), and the requantisation as separate int32 multiplier and
/// one-byte shift arrays (9 instead of 12 bytes per output with the bias). Version 2 had the same
/// row groups with 64-byte rows and (i32, i32) requantisation pairs; version 1 was row-major.
pub const FORMAT_VERSION: u16 = 3;
/// Size of the fixed header in bytes.
pub const HEADER_LEN: usize = 32;
/// Bytes per entry of the layer table.
pub const LAYER_ENTRY_LEN: usize = 8;
/// Bytes per observation channel (input multiplier, input offset, valid min, valid max).
pub const OBS_ENTRY_LEN: usize = 16;
/// Bytes per action channel (scale, offset, joint min, joint max).
pub const ACT_ENTRY_LEN: usize = 16;
/// Bytes per output channel of a layer's bias, multiplier and shift arrays together
/// (i32 bias, i32 multiplier, u8 shift).
pub const EPILOGUE_ENTRY_LEN: usize = 9;
/// Entries of an activation look-up table (one per int8 pre-activation value).
pub const LUT_LEN: usize = 256;
/// Maximum number of dense layers.
pub const MAX_LAYERS: usize = 8;
/// Maximum width of any layer input or output (keeps int32 accumulators far from overflow:
/// `4096 · 127² + 2^30 < 2^31`).
pub const MAX_DIM: usize = 4096;
/// Weight rows are cut into pieces of this many bytes (one SIMD load each), and activation
/// buffers are zero-padded to a multiple of it ([`row_stride`]), so kernels may load whole
/// pieces of the input.
pub const ROW_ALIGN: usize = 64;
/// The last, partial piece of a weight row is zero-padded to a multiple of this many bytes only
/// (groups of four products are what `vpdpbusd` / `vpmaddwd` sum), see [`row_len`].
pub const TAIL_ALIGN: usize = 4;
/// Weight rows are stored in groups of this many consecutive output rows, interleaved piece by
/// piece ([`weight_index`]), so a kernel computing a group's outputs reads one sequential stream.
pub const ROW_GROUP: usize = 8;
/// Largest accepted |int32 bias|.
pub const MAX_ABS_BIAS: i32 = 1 << 30;
/// The final layer's output is saturated to `[-Q15_ONE, Q15_ONE]`, the action `a = q / Q15_ONE`.
pub const Q15_ONE: i32 = 32767;

/// Elementwise activation of a hidden layer, applied as a 256-entry int8 look-up table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Activation {
    /// `y = x`; also the only allowed value for the output layer.
    Identity,
    /// `y = x` for `x > 0`, `e^x - 1` otherwise (ELU with α = 1).
    Elu,
    /// `y = tanh(x)`.
    Tanh,
}

impl Activation {
    /// Code stored in the blob's layer table.
    #[must_use]
    pub const fn code(self) -> u8 {
        match self {
            Activation::Identity => 0,
            Activation::Elu => 1,
            Activation::Tanh => 2,
        }
    }

    /// Inverse of [`Activation::code`].
    #[must_use]
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Activation::Identity),
            1 => Some(Activation::Elu),
            2 => Some(Activation::Tanh),
            _ => None,
        }
    }

    /// The activation in f64 (used at export time to build the LUT and by the f32 reference).
    #[must_use]
    pub fn eval(self, x: f64) -> f64 {
        match self {
            Activation::Identity => x,
            Activation::Elu => {
                if x > 0.0 {
                    x
                } else {
                    crate::softmath::exp_f64(x) - 1.0
                }
            }
            Activation::Tanh => {
                // tanh(x) = 1 - 2 / (e^{2x} + 1), saturating cleanly for large |x|.
                let e = crate::softmath::exp_f64(2.0 * x);
                1.0 - 2.0 / (e + 1.0)
            }
        }
    }
}
