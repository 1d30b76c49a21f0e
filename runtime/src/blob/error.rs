//! Typed errors for reading and writing policy blobs.

/// Which part of a blob an error refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Section {
    /// The fixed header.
    Header,
    /// The layer table.
    LayerTable,
    /// Per-observation input quantiser and valid range.
    Observation,
    /// Weights, biases, requantisation or LUT of layer `n`.
    Layer(u8),
    /// Per-action scaling and joint limits.
    Action,
    /// Calibration observations (writer only).
    Calibration,
}

/// Why a policy blob was rejected (reader) or could not be produced (writer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BlobError {
    /// Fewer bytes than the header, or than the header says the blob has.
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The first 8 bytes are not [`super::MAGIC`].
    BadMagic,
    /// A format version this runtime does not read.
    UnsupportedVersion(u16),
    /// Header length, flags or a reserved field is not what this format version requires.
    BadHeader,
    /// Zero layers, more than [`super::MAX_LAYERS`], or a width of 0 / above [`super::MAX_DIM`].
    BadShape,
    /// Layer widths do not chain (`n_obs → … → n_act`).
    LayerChainMismatch {
        /// First layer whose input width is wrong.
        layer: u8,
    },
    /// The length field or the slice length disagrees with the size implied by the shape.
    LengthMismatch {
        /// Size implied by the shape.
        expected: usize,
        /// Size found.
        actual: usize,
    },
    /// The stored CRC-32 does not match the computed one.
    ChecksumMismatch {
        /// CRC-32 stored in the last 4 bytes.
        stored: u32,
        /// CRC-32 computed over the rest.
        computed: u32,
    },
    /// Unknown activation code, or an activation on the output layer.
    BadActivation {
        /// Layer index.
        layer: u8,
    },
    /// A weight equal to -128 (weights are symmetric in `[-127, 127]`).
    WeightOutOfRange {
        /// Layer index.
        layer: u8,
    },
    /// A padding byte of a weight row is not zero.
    NonZeroPadding {
        /// Layer index.
        layer: u8,
    },
    /// A bias above [`super::MAX_ABS_BIAS`] in magnitude.
    BiasOutOfRange {
        /// Layer index.
        layer: u8,
    },
    /// A requantisation multiplier outside `[0, 2^31)` or a shift outside `1..=62`.
    BadRequant {
        /// Layer index.
        layer: u8,
    },
    /// A LUT entry equal to -128 (activations are symmetric in `[-127, 127]`).
    LutOutOfRange {
        /// Layer index.
        layer: u8,
    },
    /// A NaN or infinity where a finite float is required.
    NonFinite(Section),
    /// A range with `min > max`.
    BadRange(Section),
    /// Writer: the output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// Writer: a slice in the spec has the wrong length for the declared shape.
    SpecMismatch(Section),
    /// Writer: a scale is zero, negative or too large to express as a requantisation.
    QuantisationRange(Section),
}

impl core::fmt::Display for BlobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BlobError::Truncated { needed, got } => {
                write!(f, "policy blob truncated: need {needed} bytes, got {got}")
            }
            BlobError::BadMagic => write!(f, "not a policy blob (bad magic)"),
            BlobError::UnsupportedVersion(v) => write!(f, "unsupported policy blob version {v}"),
            BlobError::BadHeader => write!(f, "bad header field"),
            BlobError::BadShape => write!(f, "bad network shape"),
            BlobError::LayerChainMismatch { layer } => {
                write!(f, "layer {layer} input width does not match")
            }
            BlobError::LengthMismatch { expected, actual } => {
                write!(f, "blob length {actual} but shape implies {expected}")
            }
            BlobError::ChecksumMismatch { stored, computed } => {
                write!(
                    f,
                    "crc32 mismatch: stored {stored:#010x}, computed {computed:#010x}"
                )
            }
            BlobError::BadActivation { layer } => write!(f, "bad activation in layer {layer}"),
            BlobError::WeightOutOfRange { layer } => write!(f, "weight -128 in layer {layer}"),
            BlobError::NonZeroPadding { layer } => {
                write!(f, "non-zero row padding in layer {layer}")
            }
            BlobError::BiasOutOfRange { layer } => write!(f, "bias out of range in layer {layer}"),
            BlobError::BadRequant { layer } => write!(f, "bad requantisation in layer {layer}"),
            BlobError::LutOutOfRange { layer } => write!(f, "LUT entry -128 in layer {layer}"),
            BlobError::NonFinite(s) => write!(f, "non-finite value in {s:?}"),
            BlobError::BadRange(s) => write!(f, "min > max in {s:?}"),
            BlobError::BufferTooSmall { needed } => write!(f, "output buffer needs {needed} bytes"),
            BlobError::SpecMismatch(s) => write!(f, "spec slice has wrong length in {s:?}"),
            BlobError::QuantisationRange(s) => write!(f, "scale not representable in {s:?}"),
        }
    }
}
