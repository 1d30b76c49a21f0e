//! Int8 MLP inference with caller-owned, const-sized scratch.

use crate::blob::{PolicyBlob, Q15_ONE};
use crate::fixed_point::round_saturate;
use crate::kernel::VerifiedKernel;

/// Why an inference call could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum InferenceError {
    /// The observation slice length is not the blob's `n_obs`.
    ObservationShape,
    /// The output slice length is not the blob's `n_act`.
    OutputShape,
    /// The scratch is narrower than the blob's widest (padded) layer.
    ScratchTooSmall,
}

/// Activation buffers for one network evaluation: two int8 ping-pong buffers and one int32
/// accumulator buffer, each `MAX_W` wide (`MAX_W` a multiple of 64, at least
/// [`PolicyBlob::max_width`]).
#[derive(Clone, Debug)]
pub struct InferenceScratch<const MAX_W: usize> {
    input: [i8; MAX_W],
    x: [i8; MAX_W],
    y: [i8; MAX_W],
    acc: [i32; MAX_W],
}

impl<const MAX_W: usize> Default for InferenceScratch<MAX_W> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const MAX_W: usize> InferenceScratch<MAX_W> {
    /// Zeroed scratch (`const`, so it can live in a `static`).
    #[must_use]
    pub const fn new() -> Self {
        const {
            assert!(
                MAX_W.is_multiple_of(64) && MAX_W > 0,
                "MAX_W must be a positive multiple of 64"
            )
        };
        InferenceScratch {
            input: [0; MAX_W],
            x: [0; MAX_W],
            y: [0; MAX_W],
            acc: [0; MAX_W],
        }
    }

    /// Quantise a raw observation into the input buffer (`q = round(x · mul + off)`, ±127),
    /// zero-padding to the first layer's row stride.
    ///
    /// # Errors
    /// [`InferenceError::ObservationShape`] or [`InferenceError::ScratchTooSmall`].
    pub fn load_observation(
        &mut self,
        blob: &PolicyBlob<'_>,
        obs: &[f32],
    ) -> Result<(), InferenceError> {
        if obs.len() != blob.n_obs() {
            return Err(InferenceError::ObservationShape);
        }
        if blob.max_width() > MAX_W {
            return Err(InferenceError::ScratchTooSmall);
        }
        let entries = blob
            .observation_bytes()
            .chunks_exact(crate::blob::OBS_ENTRY_LEN);
        for ((&v, q), e) in obs.iter().zip(self.input.iter_mut()).zip(entries) {
            let mul = f32::from_le_bytes([e[0], e[1], e[2], e[3]]);
            let off = f32::from_le_bytes([e[4], e[5], e[6], e[7]]);
            *q = round_saturate(v * mul + off, 127) as i8;
        }
        let stride = blob.layer(0).stride;
        self.input[obs.len()..stride].fill(0);
        Ok(())
    }

    /// Run every layer on the loaded input (which stays intact, so the same observation can be
    /// evaluated again) and write the Q15 actions into `out_q15`
    /// (`n_act` values in `[-32767, 32767]`).
    ///
    /// # Errors
    /// [`InferenceError::OutputShape`] or [`InferenceError::ScratchTooSmall`].
    pub fn run(
        &mut self,
        blob: &PolicyBlob<'_>,
        kernel: VerifiedKernel,
        out_q15: &mut [i32],
    ) -> Result<(), InferenceError> {
        if out_q15.len() != blob.n_act() {
            return Err(InferenceError::OutputShape);
        }
        if blob.max_width() > MAX_W {
            return Err(InferenceError::ScratchTooSmall);
        }
        for l in 0..blob.n_layers() {
            let layer = blob.layer(l);
            let (x, y): (&[i8], &mut [i8]) = if l == 0 {
                (&self.input, &mut self.x)
            } else if l % 2 == 1 {
                (&self.x, &mut self.y)
            } else {
                (&self.y, &mut self.x)
            };
            let acc = &mut self.acc[..layer.n_out];
            // Dot products, bias and requantisation (reading the blob's little-endian entries in
            // place), then the LUT.
            let x = &x[..layer.stride];
            kernel.dense(layer.weights, layer.n_in, x, &layer.epilogue(), acc);
            match layer.lut() {
                None => {
                    for (q, &a) in out_q15.iter_mut().zip(acc.iter()) {
                        *q = a;
                    }
                }
                Some(lut) => {
                    for (v, &q) in y.iter_mut().zip(acc.iter()) {
                        *v = lut[(q + 128) as u8 as usize] as i8;
                    }
                    let next_stride = crate::blob::row_stride(layer.n_out);
                    y[layer.n_out..next_stride].fill(0);
                }
            }
        }
        Ok(())
    }

    /// Quantise `obs`, run the network and dequantise into joint targets `out` (rad or m).
    ///
    /// # Errors
    /// Any error of [`Self::load_observation`] or [`Self::run`].
    pub fn forward(
        &mut self,
        blob: &PolicyBlob<'_>,
        kernel: VerifiedKernel,
        obs: &[f32],
        out: &mut [f32],
    ) -> Result<(), InferenceError> {
        let mut q15 = [0i32; crate::blob::MAX_DIM];
        let n = blob.n_act();
        if out.len() != n {
            return Err(InferenceError::OutputShape);
        }
        self.load_observation(blob, obs)?;
        self.run(blob, kernel, &mut q15[..n])?;
        dequantise_action(blob, &q15[..n], out);
        Ok(())
    }
}

/// Output dequantisation: `a = q / 32767 ∈ [-1, 1]`, `target = offset + scale · a`.
pub fn dequantise_action(blob: &PolicyBlob<'_>, q15: &[i32], out: &mut [f32]) {
    for (j, (&q, t)) in q15.iter().zip(out.iter_mut()).enumerate() {
        let (scale, offset) = blob.action_scaling(j);
        let a = q as f32 / Q15_ONE as f32;
        *t = offset + scale * a;
    }
}
