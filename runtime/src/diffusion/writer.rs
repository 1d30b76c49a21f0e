//! The exporter: quantises an f32 diffusion student into a blob in a caller-provided buffer.

use super::layout::{DenseLayout, DiffusionDims, DiffusionLayout};
use super::reader::DiffusionBlobError;
use super::{DIFFUSION_HEADER_LEN, DIFFUSION_MAGIC, DIFFUSION_VERSION, SCHEDULE_ENTRY_LEN};
use crate::blob::{weight_index, ACT_ENTRY_LEN, OBS_ENTRY_LEN};
use crate::crc32::crc32;
use crate::softmath::{round_f64, sqrt_f64};

/// One f32 dense layer `y = W x + b`, weights row-major `[out][in]`.
#[derive(Clone, Copy, Debug)]
pub struct DenseSpec<'a> {
    /// `n_out · n_in` weights.
    pub weights: &'a [f32],
    /// `n_out` biases.
    pub bias: &'a [f32],
}

/// One pre-norm transformer block in f32.
#[derive(Clone, Copy, Debug)]
pub struct BlockSpec<'a> {
    /// LN₁ γ and β (`D` each).
    pub ln1: (&'a [f32], &'a [f32]),
    /// Query, key, value and output projections (`D → D`).
    pub qkvo: [DenseSpec<'a>; 4],
    /// LN₂ γ and β.
    pub ln2: (&'a [f32], &'a [f32]),
    /// `D → hidden`, then ELU.
    pub fc1: DenseSpec<'a>,
    /// `hidden → D`.
    pub fc2: DenseSpec<'a>,
}

/// Everything the exporter needs, borrowed from the trainer's f32 student.
#[derive(Clone, Copy, Debug)]
pub struct DiffusionSpec<'a> {
    /// The shapes.
    pub dims: DiffusionDims,
    /// LayerNorm `eps` (the trainer's 1e-5).
    pub ln_eps: f32,
    /// Normalised observations are clipped to `±obs_clip` (the trainer's 5).
    pub obs_clip: f32,
    /// The clip of every predicted `x̂₀` (1).
    pub sample_clip: f32,
    /// Per observation channel (`O` values each): normaliser mean and std, valid raw range.
    pub obs_mean: &'a [f32],
    /// See `obs_mean`.
    pub obs_std: &'a [f32],
    /// See `obs_mean`.
    pub obs_min: &'a [f32],
    /// See `obs_mean`.
    pub obs_max: &'a [f32],
    /// Per action channel (`A` values each): `target = offset + scale · a`, and the joint range.
    pub action_scale: &'a [f32],
    /// See `action_scale`.
    pub action_offset: &'a [f32],
    /// See `action_scale`.
    pub joint_min: &'a [f32],
    /// See `action_scale`.
    pub joint_max: &'a [f32],
    /// `β_k` (`K` values, f64 as the trainer computes them).
    pub betas: &'a [f64],
    /// `ᾱ_k`.
    pub alpha_bars: &'a [f64],
    /// Step tokens `W_k·emb(k) + b_k + pos₀`, `K × D`.
    pub step_tokens: &'a [f32],
    /// Position embeddings of tokens `1 … T_o + T_p`, `(T_o + T_p) × D`.
    pub positions: &'a [f32],
    /// Observation embedding `O → D`.
    pub obs_in: DenseSpec<'a>,
    /// Action embedding `A → D`.
    pub act_in: DenseSpec<'a>,
    /// The blocks (`dims.blocks` of them).
    pub blocks: &'a [BlockSpec<'a>],
    /// Final LayerNorm γ and β.
    pub ln: (&'a [f32], &'a [f32]),
    /// Output head `D → A`.
    pub head: DenseSpec<'a>,
}

fn wr_u16(out: &mut [u8], at: usize, v: u16) {
    out[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

fn wr_f32(out: &mut [u8], at: usize, v: f32) {
    out[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

fn wr_all(out: &mut [u8], at: usize, v: &[f32]) {
    for (i, &x) in v.iter().enumerate() {
        wr_f32(out, at + 4 * i, x);
    }
}

fn check(v: &[f32], len: usize, field: &'static str) -> Result<(), DiffusionBlobError> {
    if v.len() != len || !v.iter().all(|x| x.is_finite()) {
        return Err(DiffusionBlobError::SpecMismatch(field));
    }
    Ok(())
}

/// Writes one dense layer: symmetric per-row int8, `scale[o] = max_i |W[o][i]| / 127` (1 for an
/// all-zero row), `q = round(W / scale)` (half away from zero) in `[−127, 127]`.
fn write_dense(
    out: &mut [u8],
    l: &DenseLayout,
    spec: &DenseSpec<'_>,
    field: &'static str,
) -> Result<(), DiffusionBlobError> {
    check(spec.weights, l.n_in * l.n_out, field)?;
    check(spec.bias, l.n_out, field)?;
    out[l.weights..l.scale].fill(0);
    for o in 0..l.n_out {
        let row = &spec.weights[o * l.n_in..(o + 1) * l.n_in];
        let m = row.iter().fold(0.0f32, |m, w| m.max(w.abs()));
        let scale = if m > 0.0 { m / 127.0 } else { 1.0 };
        for (i, &w) in row.iter().enumerate() {
            let q = round_f64(w as f64 / scale as f64).clamp(-127.0, 127.0) as i8;
            out[l.weights + weight_index(l.n_in, l.n_out, o, i)] = q as u8;
        }
        wr_f32(out, l.scale + 4 * o, scale);
        wr_f32(out, l.bias + 4 * o, spec.bias[o]);
    }
    Ok(())
}

fn write_ln(
    out: &mut [u8],
    at: usize,
    (gamma, beta): (&[f32], &[f32]),
    d: usize,
) -> Result<(), DiffusionBlobError> {
    check(gamma, d, "layer_norm")?;
    check(beta, d, "layer_norm")?;
    wr_all(out, at, gamma);
    wr_all(out, at + 4 * d, beta);
    Ok(())
}

/// The reverse-step coefficients of step `k` in f64, rounded to f32 (the trainer's
/// `NoiseSchedule::reverse_step`): `√ᾱ_k`, `√(1−ᾱ_k)`, `c0 = √ᾱ_{k−1}β_k/(1−ᾱ_k)`,
/// `c1 = √(1−β_k)(1−ᾱ_{k−1})/(1−ᾱ_k)`, `σ = √(max((1−ᾱ_{k−1})/(1−ᾱ_k)·β_k, 1e-20))`, `ᾱ_{−1} = 1`.
fn schedule_entry(betas: &[f64], alpha_bars: &[f64], k: usize) -> [f32; 5] {
    let ab = alpha_bars[k];
    let ab_prev = if k == 0 { 1.0 } else { alpha_bars[k - 1] };
    let beta = betas[k];
    [
        sqrt_f64(ab) as f32,
        sqrt_f64(1.0 - ab) as f32,
        (sqrt_f64(ab_prev) * beta / (1.0 - ab)) as f32,
        (sqrt_f64(1.0 - beta) * (1.0 - ab_prev) / (1.0 - ab)) as f32,
        sqrt_f64(((1.0 - ab_prev) / (1.0 - ab) * beta).max(1e-20)) as f32,
    ]
}

/// Writes `spec` into `out` and returns the blob's length.
///
/// # Errors
/// [`DiffusionBlobError::BadShape`] for dimensions outside the limits,
/// [`DiffusionBlobError::SpecMismatch`] for a slice of the wrong length or a non-finite value,
/// [`DiffusionBlobError::BufferTooSmall`].
pub fn write_diffusion_blob(
    spec: &DiffusionSpec<'_>,
    out: &mut [u8],
) -> Result<usize, DiffusionBlobError> {
    let dims = spec.dims;
    let l = DiffusionLayout::new(dims).map_err(DiffusionBlobError::BadShape)?;
    if out.len() < l.total {
        return Err(DiffusionBlobError::BufferTooSmall { needed: l.total });
    }
    let positive = |v: f32| v.is_finite() && v > 0.0;
    if !positive(spec.ln_eps) {
        return Err(DiffusionBlobError::SpecMismatch("ln_eps"));
    }
    if !positive(spec.obs_clip) {
        return Err(DiffusionBlobError::SpecMismatch("obs_clip"));
    }
    if !positive(spec.sample_clip) {
        return Err(DiffusionBlobError::SpecMismatch("sample_clip"));
    }
    if spec.blocks.len() != dims.blocks {
        return Err(DiffusionBlobError::SpecMismatch("blocks"));
    }
    let out = &mut out[..l.total];
    out.fill(0);
    out[..8].copy_from_slice(&DIFFUSION_MAGIC);
    wr_u16(out, 8, DIFFUSION_VERSION);
    wr_u16(out, 10, DIFFUSION_HEADER_LEN as u16);
    out[12..16].copy_from_slice(&(l.total as u32).to_le_bytes());
    wr_u16(out, 16, dims.width as u16);
    wr_u16(out, 18, dims.hidden as u16);
    out[20] = dims.blocks as u8;
    out[21] = dims.heads as u8;
    out[22] = dims.obs_frames as u8;
    out[23] = dims.horizon as u8;
    wr_u16(out, 24, dims.n_obs as u16);
    wr_u16(out, 26, dims.n_act as u16);
    wr_u16(out, 28, dims.steps as u16);
    wr_f32(out, 32, spec.ln_eps);
    wr_f32(out, 36, spec.obs_clip);
    wr_f32(out, 40, spec.sample_clip);
    let (o, a) = (dims.n_obs, dims.n_act);
    check(spec.obs_mean, o, "obs_mean")?;
    check(spec.obs_std, o, "obs_std")?;
    check(spec.obs_min, o, "obs_min")?;
    check(spec.obs_max, o, "obs_max")?;
    for i in 0..o {
        if spec.obs_std[i] <= 0.0 || spec.obs_min[i] > spec.obs_max[i] {
            return Err(DiffusionBlobError::SpecMismatch(
                "obs_std / obs_min / obs_max",
            ));
        }
        let at = l.obs + i * OBS_ENTRY_LEN;
        wr_all(
            out,
            at,
            &[
                spec.obs_mean[i],
                spec.obs_std[i],
                spec.obs_min[i],
                spec.obs_max[i],
            ],
        );
    }
    check(spec.action_scale, a, "action_scale")?;
    check(spec.action_offset, a, "action_offset")?;
    check(spec.joint_min, a, "joint_min")?;
    check(spec.joint_max, a, "joint_max")?;
    for j in 0..a {
        if spec.joint_min[j] > spec.joint_max[j] {
            return Err(DiffusionBlobError::SpecMismatch("joint_min / joint_max"));
        }
        let at = l.act + j * ACT_ENTRY_LEN;
        wr_all(
            out,
            at,
            &[
                spec.action_scale[j],
                spec.action_offset[j],
                spec.joint_min[j],
                spec.joint_max[j],
            ],
        );
    }
    let k = dims.steps;
    let valid =
        |v: &[f64]| v.len() == k && v.iter().all(|x| x.is_finite() && *x >= 0.0 && *x < 1.0);
    if !valid(spec.betas) || !valid(spec.alpha_bars) || spec.alpha_bars.iter().any(|&x| x <= 0.0) {
        return Err(DiffusionBlobError::SpecMismatch("betas / alpha_bars"));
    }
    for s in 0..k {
        wr_all(
            out,
            l.schedule + s * SCHEDULE_ENTRY_LEN,
            &schedule_entry(spec.betas, spec.alpha_bars, s),
        );
    }
    let d = dims.width;
    check(spec.step_tokens, k * d, "step_tokens")?;
    wr_all(out, l.step_tokens, spec.step_tokens);
    check(
        spec.positions,
        (dims.obs_frames + dims.horizon) * d,
        "positions",
    )?;
    wr_all(out, l.positions, spec.positions);
    write_dense(out, &l.obs_in, &spec.obs_in, "obs_in")?;
    write_dense(out, &l.act_in, &spec.act_in, "act_in")?;
    for (bl, bs) in l.blocks[..dims.blocks].iter().zip(spec.blocks) {
        write_ln(out, bl.ln1, bs.ln1, d)?;
        for (dl, ds) in [bl.q, bl.k, bl.v, bl.o].iter().zip(&bs.qkvo) {
            write_dense(out, dl, ds, "blocks.qkvo")?;
        }
        write_ln(out, bl.ln2, bs.ln2, d)?;
        write_dense(out, &bl.fc1, &bs.fc1, "blocks.fc1")?;
        write_dense(out, &bl.fc2, &bs.fc2, "blocks.fc2")?;
    }
    write_ln(out, l.ln, spec.ln, d)?;
    write_dense(out, &l.head, &spec.head, "head")?;
    let crc = crc32(&out[..l.crc]);
    out[l.crc..l.total].copy_from_slice(&crc.to_le_bytes());
    Ok(l.total)
}
