//! The diffusion-policy student in the runtime (UniDexFPM sec. IV-B, eqs. 9-10; issue 16): its
//! versioned blob, a deterministic noise stream, and a no-alloc DDPM sampler whose denoising
//! passes are cut into equal units of work, so that a whole sample fits one policy period spread
//! over its 1 kHz ticks.
//!
//! Quantisation is int8 weights (symmetric, per output row) times int8 activations quantised per
//! token at run time (symmetric, `s = max|x| / 127`), with exact int32 dot products from the same
//! [`Kernel`](crate::Kernel)s as the MLP; everything between the products (LayerNorm, attention's
//! softmax, ELU, residuals, the reverse step) is f32 in a fixed order, so a sample is bit-identical
//! on every kernel and platform. The format is in `docs/policy-format.md` ("Diffusion blob").
//!
//! - [`layout`]: where each section of a blob starts.
//! - [`DiffusionBlob`]: the zero-copy, validating reader; [`write_diffusion_blob`]: the exporter.
//! - [`NoiseStream`]: seeded `N(0, 1)` draws (SplitMix64 and Marsaglia's polar method).
//! - [`DiffusionSampler`]: the reverse process, unit by unit; [`reference_sample`]: the same
//!   arithmetic written plainly, the bit-exact reference of the tests.
//! - [`DiffusionHost`]: the sampler inside the 1 kHz [`Controller`](crate::Controller) loop.

mod host;
pub mod layout;
mod math;
mod noise;
mod reader;
mod reference;
mod sampler;
mod writer;

pub use host::DiffusionHost;
pub use layout::{DenseLayout, DiffusionDims, DiffusionLayout};
pub use math::{elu, exp_f32, expm1_f32};
pub use noise::NoiseStream;
pub use reader::{DenseView, DiffusionBlob, DiffusionBlobError};
pub use reference::reference_sample;
pub use sampler::{
    DiffusionSampler, DiffusionScratch, SampleError, SamplerState, DEFAULT_UNIT_MACS,
};
pub use writer::{write_diffusion_blob, BlockSpec, DenseSpec, DiffusionSpec};

/// First 8 bytes of every diffusion blob.
pub const DIFFUSION_MAGIC: [u8; 8] = *b"UDXDIFFN";
/// The format version written by [`write_diffusion_blob`] and the only one
/// [`DiffusionBlob::parse`] reads.
pub const DIFFUSION_VERSION: u16 = 2;
/// Size of the fixed header (bytes).
pub const DIFFUSION_HEADER_LEN: usize = 64;
/// Largest token width `D`.
pub const MAX_WIDTH: usize = 512;
/// Largest feed-forward width (`4·D` in the trainer's blocks).
pub const MAX_HIDDEN: usize = 2048;
/// Largest number of tokens `1 + T_o + T_p`.
pub const MAX_TOKENS: usize = 16;
/// Largest observation width `O` of one frame.
pub const MAX_OBS: usize = 512;
/// Largest action width `A`.
pub const MAX_ACT: usize = 64;
/// Largest action sequence `T_p · A`.
pub const MAX_SEQUENCE: usize = 1024;
/// Largest `T_o · O` (the observation frames the sampler is conditioned on).
pub const MAX_FRAMES_LEN: usize = 4096;
/// Most transformer blocks.
pub const MAX_BLOCKS: usize = 8;
/// Most diffusion steps `K`.
pub const MAX_STEPS: usize = 100;
/// Bytes per reverse-step entry of the schedule (five f32: `√ᾱ_k`, `√(1−ᾱ_k)`, `c0_k`, `c1_k`, `σ_k`).
pub const SCHEDULE_ENTRY_LEN: usize = 20;
