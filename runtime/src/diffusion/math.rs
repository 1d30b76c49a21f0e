//! The f32 arithmetic between the integer products, written once and used by both the sampler
//! and the plain reference (so they agree bit for bit): exp, ELU, LayerNorm, per-token int8
//! quantisation and its inverse, softmax.
//!
//! Only IEEE-754 adds, multiplies, divides, `sqrtss` and bit operations, in a fixed order: the same
//! bits on every platform and kernel.

use crate::softmath::sqrt_f32;

const LOG2E: f32 = core::f32::consts::LOG2_E;
/// `ln 2` split so that `n · LN2_HI` is exact for the `n` that occur (`LN2_HI` has 9 zero low bits).
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;
/// `1.5 · 2^23`: adding it rounds to an integer kept in the low mantissa bits.
const ROUNDER: f32 = 12_582_912.0;
const ROUNDER_BITS: i32 = 0x4B40_0000;
const MIN_X: f32 = -87.3;
const MAX_X: f32 = 88.3;

/// `x = n·ln 2 + r`, `|r| ≤ ln 2 / 2`: returns `(2^n, r)` (Cody–Waite reduction).
#[inline(always)]
fn reduce(x: f32) -> (f32, f32) {
    let t = x * LOG2E + ROUNDER;
    let n = t.to_bits() as i32 - ROUNDER_BITS;
    let nf = t - ROUNDER;
    let r = x - nf * LN2_HI - nf * LN2_LO;
    (f32::from_bits(((n + 127) << 23) as u32), r)
}

/// `e^r − 1` for `|r| ≤ ln 2 / 2` by its degree-7 Taylor polynomial (error < 5e-9 relative).
#[inline(always)]
fn poly_expm1(r: f32) -> f32 {
    let p = (((((r * (1.0 / 5040.0) + 1.0 / 720.0) * r + 1.0 / 120.0) * r + 1.0 / 24.0) * r
        + 1.0 / 6.0)
        * r
        + 0.5)
        * r;
    (p + 1.0) * r
}

/// `e^x` (relative error below 2e-7), clamped to `[−87.3, 88.3]` first so the result is a normal
/// float; NaN stays NaN. Also the trainer's `nn::fast_exp`.
#[inline(always)]
#[must_use]
pub fn exp_f32(x: f32) -> f32 {
    let (scale, r) = reduce(x.clamp(MIN_X, MAX_X));
    (poly_expm1(r) + 1.0) * scale
}

/// `e^x − 1`, accurate near 0 as well, with [`exp_f32`]'s clamp (so ≈ −1 for very negative `x`).
/// Also the trainer's `nn::fast_expm1`.
#[inline(always)]
#[must_use]
pub fn expm1_f32(x: f32) -> f32 {
    let (scale, r) = reduce(x.clamp(MIN_X, MAX_X));
    scale * poly_expm1(r) + (scale - 1.0)
}

/// ELU with α = 1: `x` for `x > 0`, `e^x − 1` otherwise (the activation of the denoiser's
/// feed-forward layers).
#[inline(always)]
#[must_use]
pub fn elu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        expm1_f32(x)
    }
}

/// LayerNorm of one token: `y_i = γ_i·(x_i − μ)·r + β_i` with `μ = Σx/n`, `σ² = Σ(x − μ)²/n`,
/// `r = 1/√(σ² + eps)`; `gamma_beta` holds the `2n` little-endian f32 `γ` then `β`. Both sums are
/// [`lane_sum`]s (a fixed order, the same on every platform).
#[inline(always)]
pub(crate) fn layer_norm(x: &[f32], gamma_beta: &[u8], eps: f32, out: &mut [f32]) {
    let n = x.len();
    let mean = lane_sum(x, |v| v) / n as f32;
    let sq = lane_sum(x, |v| (v - mean) * (v - mean));
    let rstd = 1.0 / sqrt_f32(sq / n as f32 + eps);
    let (gamma, beta) = gamma_beta[..8 * n].split_at(4 * n);
    for (((o, &v), g), b) in out[..n]
        .iter_mut()
        .zip(x)
        .zip(gamma.chunks_exact(4))
        .zip(beta.chunks_exact(4))
    {
        let g = f32::from_le_bytes([g[0], g[1], g[2], g[3]]);
        let b = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        *o = g * ((v - mean) * rstd) + b;
    }
}

/// `Σ f(x_i)` in a fixed order: value `i` goes to lane `i mod 8` (lanes summed in index order),
/// then the lanes as `((l0 + l1) + (l2 + l3)) + ((l4 + l5) + (l6 + l7))`. Eight independent sums
/// instead of one chain, which the compiler vectorises; only adds, so the bits are the same on
/// every platform.
#[inline(always)]
fn lane_sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    combine(fold_lanes(x, |a, v| a + f(v)))
}

/// Folds `x` into 8 lanes from 0: value `i` into lane `i mod 8`, in index order, by `op`.
#[inline(always)]
fn fold_lanes(x: &[f32], op: impl Fn(f32, f32) -> f32) -> [f32; 8] {
    let mut l = [0.0f32; 8];
    let mut chunks = x.chunks_exact(8);
    for c in &mut chunks {
        for (a, &v) in l.iter_mut().zip(c) {
            *a = op(*a, v);
        }
    }
    for (a, &v) in l.iter_mut().zip(chunks.remainder()) {
        *a = op(*a, v);
    }
    l
}

/// The 8 lanes summed as `((l0 + l1) + (l2 + l3)) + ((l4 + l5) + (l6 + l7))`.
#[inline(always)]
fn combine(l: [f32; 8]) -> f32 {
    ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]))
}

/// `Σ a_i · b_i` over the shorter length in [`lane_sum`]'s order.
#[inline(always)]
pub(crate) fn lane_dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut l = [0.0f32; 8];
    let (ac, bc) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for i in 0..8 {
            l[i] += x[i] * y[i];
        }
    }
    for i in 0..ar.len() {
        l[i] += ar[i] * br[i];
    }
    combine(l)
}

/// Symmetric int8 quantisation of one token: `q_i = round(x_i · 127 / m)` (to nearest, ties to even)
/// with `m = max|x_i|`,
/// zero-padding `q` after `x.len()`; returns the scale `s = m / 127` (0 for an all-zero token,
/// whose `q` is all zero).
#[inline(always)]
pub(crate) fn quantise_token(x: &[f32], q: &mut [i8]) -> f32 {
    // The max over 8 lanes, then over the lanes: `max` is exact and ignores NaN in any order, so
    // this is the sequential fold's value, in a form the compiler vectorises.
    let m = fold_lanes(x, |m, v| m.max(v.abs()))
        .iter()
        .fold(0.0f32, |m, &v| m.max(v));
    if !(m > 0.0 && m < f32::INFINITY) {
        // NaN and infinity cannot arise from a validated blob and observation (every value is
        // finite and bounded); an all-zero token quantises to zero.
        q.fill(0);
        return 0.0;
    }
    let inv = 127.0 / m;
    for (qi, &v) in q.iter_mut().zip(x) {
        // |v·inv| ≤ 127 (m is the largest |v|, and the product rounds to at most 127), so adding
        // 1.5·2^23 rounds it to the nearest integer, ties to even, exactly, and leaves that
        // integer in the low mantissa bits; a NaN value (ignored by the max) quantises to 0.
        let t = v * inv + ROUNDER;
        let n = (t.to_bits() as i32).wrapping_sub(ROUNDER_BITS) as i8;
        *qi = if t.is_nan() { 0 } else { n };
    }
    q[x.len()..].fill(0);
    m / 127.0
}

/// One output of a dense layer from its exact integer sum: `y = acc · (s_x · s_w) + b`.
#[inline(always)]
pub(crate) fn dequantise(acc: i32, token_scale: f32, weight_scale: f32, bias: f32) -> f32 {
    acc as f32 * (token_scale * weight_scale) + bias
}

/// Softmax of `s` in place over its first `n` entries: `e_j = exp(s_j − max)`, `p_j = e_j / Σe`.
#[inline(always)]
pub(crate) fn softmax(s: &mut [f32]) {
    let mut max = f32::NEG_INFINITY;
    for &v in s.iter() {
        if v > max {
            max = v;
        }
    }
    let mut sum = 0.0f32;
    for v in s.iter_mut() {
        *v = exp_f32(*v - max);
        sum += *v;
    }
    for v in s.iter_mut() {
        *v /= sum;
    }
}

/// A little-endian f32 at byte `at`.
#[inline(always)]
pub(crate) fn rd_f32(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_and_expm1_are_within_2e7_relative_of_f64() {
        let mut worst = 0.0f64;
        for i in 0..=100_000 {
            let x = -80.0 + 160.0 * (i as f32 / 100_000.0);
            let want = (x as f64).exp();
            worst = worst.max(((exp_f32(x) as f64 - want) / want).abs());
            let want = (x as f64).exp_m1();
            if want.abs() > 1e-30 {
                worst = worst.max(((expm1_f32(x) as f64 - want) / want).abs());
            }
        }
        assert!(worst < 2e-7, "{worst}");
        assert_eq!(elu(2.5), 2.5);
        assert!((elu(-1.0) - (-0.632_120_56)).abs() < 1e-7);
        assert!(exp_f32(f32::NAN).is_nan());
    }

    /// The plain form: a sequential max, then `(v · inv + 1.5·2^23) − 1.5·2^23` as an integer.
    fn quantise_plain(x: &[f32], q: &mut [i8]) -> f32 {
        let m = x.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        if !(m > 0.0 && m < f32::INFINITY) {
            q.fill(0);
            return 0.0;
        }
        let inv = 127.0 / m;
        for (qi, &v) in q.iter_mut().zip(x) {
            *qi = ((v * inv + ROUNDER) - ROUNDER) as i32 as i8;
        }
        q[x.len()..].fill(0);
        m / 127.0
    }

    #[test]
    fn token_quantisation_matches_the_plain_form_bit_for_bit() {
        // Every length around the 8-lane chunks, values over many magnitudes, ties, zeros, and a
        // NaN among finite values (ignored by the max, quantised to 0 by both).
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (seed >> 33) as u32
        };
        for len in 1..=70usize {
            for case in 0..40 {
                let x: Vec<f32> = (0..len)
                    .map(|i| {
                        let r = next();
                        match (case + i) % 9 {
                            0 => 0.0,
                            1 => -0.0,
                            2 => (r % 255) as f32 - 127.0,
                            3 => ((r % 255) as f32 - 127.0) + 0.5,
                            _ => {
                                f32::from_bits(0x3000_0000 + (r % 0x1800_0000))
                                    * if r & 1 == 0 { 1.0 } else { -1.0 }
                            }
                        }
                    })
                    .collect();
                let mut x = x;
                if case == 39 {
                    x[len / 2] = f32::NAN;
                }
                let (mut a, mut b) = (vec![7i8; len + 9], vec![7i8; len + 9]);
                let sa = quantise_token(&x, &mut a);
                let sb = quantise_plain(&x, &mut b);
                assert_eq!(sa.to_bits(), sb.to_bits(), "scale, len {len} case {case}");
                assert_eq!(a, b, "values, len {len} case {case}");
            }
        }
    }

    #[test]
    fn token_quantisation_is_symmetric_and_saturates_at_the_max() {
        let x = [0.5f32, -1.0, 0.25, 0.0];
        let mut q = [9i8; 8];
        let s = quantise_token(&x, &mut q);
        assert_eq!(s, 1.0 / 127.0);
        // 0.5 · 127 = 63.5 rounds to the even 64, 0.25 · 127 = 31.75 to 32.
        assert_eq!(q, [64, -127, 32, 0, 0, 0, 0, 0]);
        let mut q = [0i8; 3];
        quantise_token(&[2.5 / 127.0, 3.5 / 127.0, -1.0], &mut q[..3]);
        assert_eq!(q, [2, 4, -127]);
        let mut q = [9i8; 4];
        assert_eq!(quantise_token(&[0.0; 4], &mut q), 0.0);
        assert_eq!(q, [0; 4]);
    }
}
