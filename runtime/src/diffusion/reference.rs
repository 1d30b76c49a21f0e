//! The sampler's arithmetic written plainly: one whole sample, every dense layer as a naive
//! integer dot product over all its rows at once. The tests hold the unit-by-unit
//! [`DiffusionSampler`](super::DiffusionSampler) on every kernel to it bit for bit.

use super::math::dequantise;
use super::noise::NoiseStream;
use super::reader::DiffusionBlob;
use super::sampler::{
    normalise_frames, op_at, op_shape, ops_per_pass, prepare, reverse_step, store, Op, SampleError,
};
use super::DiffusionScratch;
use crate::blob::row_stride;

/// One sample of `blob` for the raw observation frames `frames` (`T_o · O` values, oldest first),
/// with the noise of `NoiseStream::for_sample(seed, index)`, written into `out` (`T_p · A`
/// values). `scratch` is working memory.
///
/// # Errors
/// [`SampleError::ObservationShape`] or [`SampleError::OutputShape`] for slices of the wrong
/// length.
pub fn reference_sample(
    blob: &DiffusionBlob<'_>,
    frames: &[f32],
    seed: u64,
    index: u64,
    scratch: &mut DiffusionScratch,
    out: &mut [f32],
) -> Result<(), SampleError> {
    let d = blob.dims();
    if frames.len() != d.obs_frames * d.n_obs {
        return Err(SampleError::ObservationShape);
    }
    let n = d.horizon * d.n_act;
    if out.len() != n {
        return Err(SampleError::OutputShape);
    }
    let s = scratch;
    s.history_mut()[..frames.len()].copy_from_slice(frames);
    normalise_frames(blob, s);
    let mut noise = NoiseStream::for_sample(seed, index);
    noise.fill(&mut s.x_mut()[..n]);
    for pass in 0..d.steps {
        let k = d.steps - 1 - pass;
        let first = if pass == 0 { 0 } else { 1 };
        for j in first..ops_per_pass(d.blocks) {
            let op = op_at(j, d.blocks);
            prepare(blob, s, op, k);
            let (dense, t0, tokens) = op_shape(blob, op);
            let view = blob.dense(&dense);
            let stride = row_stride(dense.n_in);
            for t in t0..t0 + tokens {
                for o in 0..dense.n_out {
                    let mut acc = 0i32;
                    for i in 0..dense.n_in {
                        acc += view.weight(o, i) as i32 * s.xq_row(t, stride)[i] as i32;
                    }
                    let y = dequantise(acc, s.token_scale(t), view.scale(o), view.bias(o));
                    store(blob, s, op, t, o, y);
                }
            }
            if op == Op::Head {
                if k > 0 {
                    noise.fill(&mut s.z_mut()[..n]);
                }
                reverse_step(blob, s, k);
            }
        }
    }
    out.copy_from_slice(&s.x_mut()[..n]);
    Ok(())
}
