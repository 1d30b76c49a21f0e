//! Exporter: quantises an f32 policy and writes a blob into a caller-provided buffer.
//!
//! All scales and zero points are folded here, at export time, so the runtime does integer work
//! only between input quantisation and output dequantisation:
//! - input: `q0 = round(x · mul + off)`, `mul = 1 / (std · s0)`, `off = -mean · mul`,
//!   `s0 = obs_clip / 127` (the normaliser's clip at `±obs_clip` standard deviations);
//! - weights: symmetric per-output-channel int8, `s_w[o] = max_i |W[o][i]| / 127`;
//! - biases: int32 in units of `s_in · s_w[o]`;
//! - hidden outputs: pre-activation scale `s_pre = A / 127` with `A` the largest |pre-activation|
//!   seen on the calibration observations, requantisation `M = s_in · s_w[o] / s_pre` as a Q31
//!   multiplier and shift, activation LUT `lut[q] = round(act(q · s_pre) / s_out)`;
//! - output layer: `M = s_in · s_w[o] · 32767`, i.e. an action in Q15 saturated to `[-1, 1]`.

use super::{
    weight_index, Activation, BlobError, Layout, Section, ACT_ENTRY_LEN, FORMAT_VERSION,
    HEADER_LEN, LAYER_ENTRY_LEN, LUT_LEN, MAGIC, MAX_ABS_BIAS, MAX_DIM, MAX_LAYERS, OBS_ENTRY_LEN,
    Q15_ONE,
};
use crate::crc32::crc32;
use crate::fixed_point::{round_saturate, Requant};
use crate::reference;
use crate::softmath::round_f64;

/// One dense layer in f32, as the trainer holds it: `y = act(W x + b)`.
#[derive(Clone, Copy, Debug)]
pub struct LayerSpec<'a> {
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// Weights, row-major `[out][in]` (`n_out · n_in` values).
    pub weights: &'a [f32],
    /// Biases (`n_out` values).
    pub bias: &'a [f32],
    /// Activation after the affine map (must be `Identity` for the output layer).
    pub activation: Activation,
}

/// Everything the exporter needs, borrowed from the trainer.
#[derive(Clone, Copy, Debug)]
pub struct BlobSpec<'a> {
    /// Dense layers from observation to action.
    pub layers: &'a [LayerSpec<'a>],
    /// Observation normaliser mean (`n_obs` values, raw observation units).
    pub obs_mean: &'a [f32],
    /// Observation normaliser standard deviation (`n_obs` values, > 0).
    pub obs_std: &'a [f32],
    /// Normalised observations are clipped to `±obs_clip` (standard deviations), e.g. 5.0.
    pub obs_clip: f32,
    /// Smallest accepted raw observation per channel (`n_obs` values).
    pub obs_min: &'a [f32],
    /// Largest accepted raw observation per channel (`n_obs` values).
    pub obs_max: &'a [f32],
    /// Action scale per joint: `target = offset + scale · a`, `a ∈ [-1, 1]` (rad or m).
    pub action_scale: &'a [f32],
    /// Action offset per joint (rad or m).
    pub action_offset: &'a [f32],
    /// Joint position lower limits (rad or m).
    pub joint_min: &'a [f32],
    /// Joint position upper limits (rad or m).
    pub joint_max: &'a [f32],
    /// Calibration observations, row-major `[k][n_obs]` (`k ≥ 1`), used to pick the int8
    /// scale of each hidden layer's pre-activation.
    pub calibration: &'a [f32],
}

impl BlobSpec<'_> {
    /// Observation width declared by the first layer.
    #[must_use]
    pub fn n_obs(&self) -> usize {
        self.layers.first().map_or(0, |l| l.n_in)
    }

    /// Action width declared by the last layer.
    #[must_use]
    pub fn n_act(&self) -> usize {
        self.layers.last().map_or(0, |l| l.n_out)
    }

    /// Check shapes and slice lengths, returning the blob layout.
    ///
    /// # Errors
    /// [`BlobError::BadShape`], [`BlobError::LayerChainMismatch`], [`BlobError::SpecMismatch`],
    /// [`BlobError::BadActivation`], [`BlobError::NonFinite`] or [`BlobError::BadRange`].
    pub fn check(&self) -> Result<Layout, BlobError> {
        let n = self.layers.len();
        if n == 0 || n > MAX_LAYERS {
            return Err(BlobError::BadShape);
        }
        let mut dims = [0usize; MAX_LAYERS + 1];
        dims[0] = self.layers[0].n_in;
        for (i, l) in self.layers.iter().enumerate() {
            if l.n_in != dims[i] {
                return Err(BlobError::LayerChainMismatch { layer: i as u8 });
            }
            dims[i + 1] = l.n_out;
            let tag = Section::Layer(i as u8);
            if l.n_in > MAX_DIM || l.n_out > MAX_DIM {
                return Err(BlobError::BadShape);
            }
            if l.weights.len() != l.n_in * l.n_out || l.bias.len() != l.n_out {
                return Err(BlobError::SpecMismatch(tag));
            }
            if i + 1 == n && l.activation != Activation::Identity {
                return Err(BlobError::BadActivation { layer: i as u8 });
            }
            if !all_finite(l.weights) || !all_finite(l.bias) {
                return Err(BlobError::NonFinite(tag));
            }
        }
        let layout = Layout::new(&dims[..=n])?;
        let (n_obs, n_act) = (layout.n_obs, layout.n_act);
        let obs = [self.obs_mean, self.obs_std, self.obs_min, self.obs_max];
        if obs.iter().any(|s| s.len() != n_obs) {
            return Err(BlobError::SpecMismatch(Section::Observation));
        }
        if obs.iter().any(|s| !all_finite(s)) || !self.obs_clip.is_finite() {
            return Err(BlobError::NonFinite(Section::Observation));
        }
        if self.obs_std.iter().any(|&s| s <= 0.0) || self.obs_clip <= 0.0 {
            return Err(BlobError::QuantisationRange(Section::Observation));
        }
        if self.obs_min.iter().zip(self.obs_max).any(|(a, b)| a > b) {
            return Err(BlobError::BadRange(Section::Observation));
        }
        let act = [
            self.action_scale,
            self.action_offset,
            self.joint_min,
            self.joint_max,
        ];
        if act.iter().any(|s| s.len() != n_act) {
            return Err(BlobError::SpecMismatch(Section::Action));
        }
        if act.iter().any(|s| !all_finite(s)) {
            return Err(BlobError::NonFinite(Section::Action));
        }
        if self
            .joint_min
            .iter()
            .zip(self.joint_max)
            .any(|(a, b)| a > b)
        {
            return Err(BlobError::BadRange(Section::Action));
        }
        if self.calibration.is_empty() || !self.calibration.len().is_multiple_of(n_obs) {
            return Err(BlobError::SpecMismatch(Section::Calibration));
        }
        if !all_finite(self.calibration) {
            return Err(BlobError::NonFinite(Section::Calibration));
        }
        Ok(layout)
    }
}

fn all_finite(s: &[f32]) -> bool {
    s.iter().all(|x| x.is_finite())
}

fn put_u16(out: &mut [u8], at: usize, v: u16) {
    out[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

fn put_u32(out: &mut [u8], at: usize, v: u32) {
    out[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

fn put_f32(out: &mut [u8], at: usize, v: f32) {
    put_u32(out, at, v.to_bits());
}

/// Express a positive real multiplier as `m · 2^-shift` with `m` a Q31 mantissa.
fn requant_of(m: f64, section: Section) -> Result<Requant, BlobError> {
    if !(m.is_finite() && m > 0.0) {
        return Err(BlobError::QuantisationRange(section));
    }
    // m = f · 2^e with f in [0.5, 1).
    let (mut f, mut e) = (m, 0i32);
    while f >= 1.0 {
        f *= 0.5;
        e += 1;
    }
    while f < 0.5 {
        f *= 2.0;
        e -= 1;
    }
    let mut mant = round_f64(f * 2147483648.0) as i64;
    if mant == 1i64 << 31 {
        mant = 1 << 30;
        e += 1;
    }
    let mut shift = 31 - e;
    if shift < Requant::MIN_SHIFT as i32 {
        return Err(BlobError::QuantisationRange(section));
    }
    if shift > Requant::MAX_SHIFT as i32 {
        // Tiny multiplier: denormalise the mantissa (it may become 0, i.e. output 0).
        let extra = (shift - Requant::MAX_SHIFT as i32).min(63);
        mant = if extra >= 63 {
            0
        } else {
            (mant + (1 << (extra - 1))) >> extra
        };
        shift = Requant::MAX_SHIFT as i32;
    }
    Ok(Requant {
        multiplier: mant as i32,
        shift: shift as u32,
    })
}

/// Largest |pre-activation| of each layer over the calibration rows (f32 reference forward).
fn calibrate(spec: &BlobSpec<'_>, layout: &Layout) -> [f64; MAX_LAYERS] {
    let mut amax = [0f64; MAX_LAYERS];
    let mut scratch = [0f32; 2 * MAX_DIM];
    let mut out = [0f32; MAX_DIM];
    for row in spec.calibration.chunks_exact(layout.n_obs) {
        reference::forward_f32_observed(
            spec,
            row,
            &mut scratch,
            &mut out[..layout.n_act],
            |l, pre| {
                for &v in pre {
                    amax[l] = amax[l].max((v as f64).abs());
                }
            },
        );
    }
    amax
}

/// Quantise `spec` and write the blob into `out`; returns the number of bytes written.
///
/// The result is deterministic: the same spec gives the same bytes on every platform.
///
/// # Errors
/// Any error of [`BlobSpec::check`], [`BlobError::BufferTooSmall`] when `out` is shorter than
/// the blob, or [`BlobError::QuantisationRange`] when a scale cannot be represented.
pub fn write_blob(spec: &BlobSpec<'_>, out: &mut [u8]) -> Result<usize, BlobError> {
    let layout = spec.check()?;
    if out.len() < layout.total {
        return Err(BlobError::BufferTooSmall {
            needed: layout.total,
        });
    }
    let out = &mut out[..layout.total];
    out.fill(0);
    out[..8].copy_from_slice(&MAGIC);
    put_u16(out, 8, FORMAT_VERSION);
    put_u16(out, 10, HEADER_LEN as u16);
    put_u32(out, 12, layout.total as u32);
    put_u16(out, 16, layout.n_obs as u16);
    put_u16(out, 18, layout.n_act as u16);
    put_u16(out, 20, layout.n_layers as u16);

    // Input quantiser.
    let s0 = spec.obs_clip as f64 / 127.0;
    for i in 0..layout.n_obs {
        let mul = 1.0 / (spec.obs_std[i] as f64 * s0);
        let off = -(spec.obs_mean[i] as f64) * mul;
        let (mul, off) = (mul as f32, off as f32);
        if !(mul.is_finite() && off.is_finite()) {
            return Err(BlobError::QuantisationRange(Section::Observation));
        }
        let at = layout.obs + i * OBS_ENTRY_LEN;
        put_f32(out, at, mul);
        put_f32(out, at + 4, off);
        put_f32(out, at + 8, spec.obs_min[i]);
        put_f32(out, at + 12, spec.obs_max[i]);
    }

    let amax = calibrate(spec, &layout);
    let mut s_in = s0;
    for (l, ls) in spec.layers.iter().enumerate() {
        let ll = layout.layers[l];
        let tag = Section::Layer(l as u8);
        let last = l + 1 == layout.n_layers;
        let t = layout.layer_table + l * LAYER_ENTRY_LEN;
        put_u16(out, t, ll.n_in as u16);
        put_u16(out, t + 2, ll.n_out as u16);
        out[t + 4] = ls.activation.code();

        let a = if amax[l] > 0.0 { amax[l] } else { 1.0 };
        let s_pre = a / 127.0;
        for o in 0..ll.n_out {
            let row = &ls.weights[o * ll.n_in..(o + 1) * ll.n_in];
            let wmax = row.iter().fold(0f64, |m, &w| m.max((w as f64).abs()));
            let s_w = if wmax > 0.0 { wmax / 127.0 } else { 1.0 };
            for (i, &w) in row.iter().enumerate() {
                let q = round_f64(w as f64 / s_w).clamp(-127.0, 127.0) as i8;
                out[ll.weights + weight_index(ll.n_in, ll.n_out, o, i)] = q as u8;
            }
            let acc_scale = s_in * s_w;
            let b = round_f64(ls.bias[o] as f64 / acc_scale);
            if b.is_nan() || b.abs() > MAX_ABS_BIAS as f64 {
                return Err(BlobError::QuantisationRange(tag));
            }
            put_u32(out, ll.bias + o * 4, b as i32 as u32);
            let m = if last {
                acc_scale * Q15_ONE as f64
            } else {
                acc_scale / s_pre
            };
            let r = requant_of(m, tag)?;
            put_u32(out, ll.multiplier + o * 4, r.multiplier as u32);
            // `requant_of` keeps the shift in `1..=62`.
            out[ll.shift + o] = r.shift as u8;
        }
        if !last {
            let act = ls.activation;
            let hi = act.eval(a).abs().max(act.eval(-a).abs());
            let s_out = if hi > 0.0 { hi / 127.0 } else { 1.0 };
            for k in 0..LUT_LEN {
                let q = k as i32 - 128;
                let y = act.eval(q as f64 * s_pre) / s_out;
                out[ll.lut + k] = round_saturate(y as f32, 127) as i8 as u8;
            }
            s_in = s_out;
        }
    }

    for j in 0..layout.n_act {
        let at = layout.act + j * ACT_ENTRY_LEN;
        put_f32(out, at, spec.action_scale[j]);
        put_f32(out, at + 4, spec.action_offset[j]);
        put_f32(out, at + 8, spec.joint_min[j]);
        put_f32(out, at + 12, spec.joint_max[j]);
    }
    let crc = crc32(&out[..layout.crc]);
    put_u32(out, layout.crc, crc);
    Ok(layout.total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requant_mantissa_is_normalised_and_accurate() {
        for &m in &[1.0e-6, 0.0123, 0.5, 0.999_999_9, 1.0, 3.75, 1234.5] {
            let r = requant_of(m, Section::Header).unwrap();
            assert!(r.multiplier >= 1 << 30, "{m}");
            let back = r.multiplier as f64 / (1u64 << r.shift) as f64;
            assert!(((back - m) / m).abs() < 1e-9, "{m} -> {back}");
        }
        let tiny = requant_of(1e-30, Section::Header).unwrap();
        assert_eq!(tiny.shift, Requant::MAX_SHIFT);
        assert!(requant_of(0.0, Section::Header).is_err());
        assert!(requant_of(1e12, Section::Header).is_err());
    }
}
