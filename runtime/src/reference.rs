//! Plain reference forwards the trainer uses to check exports and kernels.
//!
//! - [`forward_f32`]: the float policy exactly as specified in a [`BlobSpec`] (what the trainer
//!   evaluates), for accuracy comparisons of the quantised path.
//! - [`forward_quantised`]: the integer network of a [`PolicyBlob`] written as simple scalar
//!   loops; every optimised kernel must match it bit for bit.

use crate::blob::{BlobError, BlobSpec, PolicyBlob, Q15_ONE};
use crate::fixed_point::round_saturate;
use crate::inference::{dequantise_action, InferenceError};

/// `Σ a[i] · b[i]` in a fixed order: 16 interleaved partial sums (lane `i % 16`), added
/// pairwise at the end. Deterministic, and vectorisable by the compiler.
fn dot_f32(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0f32; 16];
    let mut ca = a.chunks_exact(16);
    let mut cb = b.chunks_exact(16);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..16 {
            lanes[k] += x[k] * y[k];
        }
    }
    for (k, (x, y)) in ca.remainder().iter().zip(cb.remainder()).enumerate() {
        lanes[k] += x * y;
    }
    let mut width = 16;
    while width > 1 {
        width /= 2;
        for k in 0..width {
            lanes[k] += lanes[k + width];
        }
    }
    lanes[0]
}

/// f32 forward of `spec` through its normaliser, layers and action scaling, calling
/// `observe(layer, pre_activation)` for every layer. `scratch` needs `2 · MAX_DIM` floats
/// (or at least twice the widest layer).
pub(crate) fn forward_f32_observed<F: FnMut(usize, &[f32])>(
    spec: &BlobSpec<'_>,
    obs: &[f32],
    scratch: &mut [f32],
    out: &mut [f32],
    mut observe: F,
) {
    let width = spec
        .layers
        .iter()
        .map(|l| l.n_in.max(l.n_out))
        .max()
        .unwrap_or(0);
    let (a, b) = scratch.split_at_mut(scratch.len() / 2);
    let (mut x, mut y) = (&mut a[..width], &mut b[..width]);
    let clip = spec.obs_clip;
    for i in 0..obs.len() {
        let z = (obs[i] - spec.obs_mean[i]) / spec.obs_std[i];
        x[i] = z.clamp(-clip, clip);
    }
    let n = spec.layers.len();
    for (l, layer) in spec.layers.iter().enumerate() {
        for o in 0..layer.n_out {
            let row = &layer.weights[o * layer.n_in..(o + 1) * layer.n_in];
            y[o] = layer.bias[o] + dot_f32(row, &x[..layer.n_in]);
        }
        observe(l, &y[..layer.n_out]);
        if l + 1 < n {
            for v in &mut y[..layer.n_out] {
                *v = layer.activation.eval(*v as f64) as f32;
            }
        }
        core::mem::swap(&mut x, &mut y);
    }
    for (j, o) in out.iter_mut().enumerate() {
        let a = x[j].clamp(-1.0, 1.0);
        *o = spec.action_offset[j] + spec.action_scale[j] * a;
    }
}

/// f32 reference policy: `target = offset + scale · clamp(MLP(clip((x - mean) / std)), -1, 1)`.
///
/// `scratch` must hold at least twice the widest layer (floats); `out` receives `n_act` joint
/// targets (rad or m).
///
/// # Errors
/// Any [`BlobSpec::check`] error, or [`BlobError::SpecMismatch`] when `obs`, `out` or `scratch`
/// have the wrong length.
pub fn forward_f32(
    spec: &BlobSpec<'_>,
    obs: &[f32],
    scratch: &mut [f32],
    out: &mut [f32],
) -> Result<(), BlobError> {
    let layout = spec.check()?;
    let width = spec
        .layers
        .iter()
        .map(|l| l.n_in.max(l.n_out))
        .max()
        .unwrap_or(0);
    if obs.len() != layout.n_obs || out.len() != layout.n_act || scratch.len() < 2 * width {
        return Err(BlobError::SpecMismatch(crate::blob::Section::Observation));
    }
    forward_f32_observed(spec, obs, &mut scratch[..2 * width], out, |_, _| {});
    Ok(())
}

/// Scalar integer reference of the quantised network: input quantisation, int8 × int8 → int32
/// dot products, bias, fixed-point requantisation, LUT activation, Q15 output, dequantisation.
///
/// `scratch` must hold `2 · blob.max_width()` bytes; `out_q15` (may be empty) receives the Q15
/// actions, `out` the joint targets (rad or m).
///
/// # Errors
/// [`InferenceError::ObservationShape`] / [`InferenceError::OutputShape`] /
/// [`InferenceError::ScratchTooSmall`] on wrong slice lengths.
pub fn forward_quantised(
    blob: &PolicyBlob<'_>,
    obs: &[f32],
    scratch: &mut [i8],
    out: &mut [f32],
) -> Result<(), InferenceError> {
    let mut q15 = [0i32; crate::blob::MAX_DIM];
    forward_quantised_q15(blob, obs, scratch, &mut q15[..blob.n_act()])?;
    if out.len() != blob.n_act() {
        return Err(InferenceError::OutputShape);
    }
    dequantise_action(blob, &q15[..blob.n_act()], out);
    Ok(())
}

/// Like [`forward_quantised`] but stops at the Q15 actions (`out_q15.len() == n_act`).
///
/// # Errors
/// As [`forward_quantised`].
pub fn forward_quantised_q15(
    blob: &PolicyBlob<'_>,
    obs: &[f32],
    scratch: &mut [i8],
    out_q15: &mut [i32],
) -> Result<(), InferenceError> {
    let w = blob.max_width();
    if obs.len() != blob.n_obs() {
        return Err(InferenceError::ObservationShape);
    }
    if out_q15.len() != blob.n_act() {
        return Err(InferenceError::OutputShape);
    }
    if scratch.len() < 2 * w {
        return Err(InferenceError::ScratchTooSmall);
    }
    let (a, b) = scratch.split_at_mut(w);
    let (mut x, mut y) = (a, &mut b[..w]);
    for (i, &v) in obs.iter().enumerate() {
        let (mul, off) = blob.input_quant(i);
        x[i] = round_saturate(v * mul + off, 127) as i8;
    }
    for l in 0..blob.n_layers() {
        let layer = blob.layer(l);
        for o in 0..layer.n_out {
            let mut acc: i32 = layer.bias(o);
            for i in 0..layer.n_in {
                acc += layer.weight(o, i) as i32 * x[i] as i32;
            }
            if layer.is_output() {
                out_q15[o] = layer.requant(o).apply_clamped(acc, -Q15_ONE, Q15_ONE);
            } else {
                let pre = layer.requant(o).apply_clamped(acc, -128, 127);
                y[o] = layer.activate(pre);
            }
        }
        core::mem::swap(&mut x, &mut y);
    }
    Ok(())
}
