//! Network layers with explicit forward and backward passes, on faer.
//!
//! Every layer implements [`Layer`]: `forward` caches what `backward` needs, `backward` returns the input
//! gradient and adds parameter gradients into each [`Param`]. There is no autodiff engine: containers such
//! as [`Mlp`] call their children's backward passes in reverse order by hand.
//!
//! Determinism: every reduction (bias gradients, norms, softmax sums, gradient-norm clipping) runs in a
//! fixed order, and faer's matmul gives the same bits for `Par::Seq` and `Par::rayon(n)` (each output
//! element is accumulated over the whole inner dimension by one thread), so forward + backward + Adam are
//! bit-identical across runs and thread counts on one CPU feature level (`tests/nn_determinism.rs`).
mod adam;
mod attention;
mod attention_pool;
mod checkpoint;
mod chunks;
mod elu;
mod exp;
#[cfg(test)]
mod gradcheck;
mod init;
mod layer_norm;
mod linear;
mod matmul;
mod mlp;
mod param;
mod pointnet;
mod softmax;
mod tensor;
mod transformer;
mod wide;

pub use adam::Adam;
pub use attention::MultiHeadAttention;
pub use attention_pool::AttentionPool;
pub use checkpoint::{
    cpu_features, load_checkpoint, save_checkpoint, CheckpointMeta, CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
};
pub use elu::Elu;
pub use exp::{fast_exp, fast_expm1};
pub use faer::{Accum, Par};
pub use init::{normal, orthogonal, uniform, Init};
pub use layer_norm::LayerNorm;
pub use linear::Linear;
pub use matmul::{matmul, Transpose};
pub use mlp::Mlp;
pub(crate) use param::join as join_name;
pub use param::{Layer, Param, Parameters};
pub use pointnet::PointNet;
pub use softmax::{softmax_backward_in_place, softmax_in_place};
pub use tensor::Tensor;
pub use transformer::TransformerBlock;
