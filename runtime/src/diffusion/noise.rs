//! Seeded Gaussian noise for the DDPM sampler, in plain arithmetic (the same bits everywhere).

use crate::softmath::sqrt_f64;

/// `N(0, 1)` draws: SplitMix64 (Steele, Lea & Flood 2014) for uniforms, Marsaglia's polar method
/// for pairs of Gaussians. A sample's stream is a function of the sampler's seed and the sample's
/// index only ([`NoiseStream::for_sample`]), so a replay that feeds the same observations draws the
/// same noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NoiseStream {
    state: u64,
    spare: Option<u32>,
}

/// More rejected pairs in a row than this (probability `0.215^64 < 1e-42`) give a 0 draw, so a
/// draw's time is bounded.
const MAX_TRIES: u32 = 64;

impl NoiseStream {
    /// The stream of sample `index` of a sampler seeded with `seed`.
    #[must_use]
    pub const fn for_sample(seed: u64, index: u64) -> Self {
        let mut s = NoiseStream {
            state: seed ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03),
            spare: None,
        };
        // Decorrelate neighbouring indices before the first draw.
        s.next_u64();
        NoiseStream {
            state: s.state,
            spare: None,
        }
    }

    /// The next 64 random bits (SplitMix64).
    pub const fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform draw in `[−1, 1)` with 53 random bits.
    fn symmetric(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
    }

    /// The next `N(0, 1)` draw (as f32).
    pub fn normal(&mut self) -> f32 {
        if let Some(bits) = self.spare.take() {
            return f32::from_bits(bits);
        }
        for _ in 0..MAX_TRIES {
            let (u, v) = (self.symmetric(), self.symmetric());
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let f = sqrt_f64(-2.0 * ln_f64(s) / s);
                self.spare = Some(((v * f) as f32).to_bits());
                return (u * f) as f32;
            }
        }
        0.0
    }

    /// Fills `out` with draws in order.
    pub fn fill(&mut self, out: &mut [f32]) {
        for v in out.iter_mut() {
            *v = self.normal();
        }
    }
}

/// `ln x` for `x ∈ (0, 1]`-like normal positive inputs: `x = m·2^e` with `m ∈ [1/√2, √2)`, then
/// `ln m = 2·atanh(t)`, `t = (m − 1)/(m + 1)`, `|t| ≤ 0.172`, by 12 terms of its series (error
/// below 1e-17), plus `e·ln 2`.
fn ln_f64(x: f64) -> f64 {
    let bits = x.to_bits();
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | (1023u64 << 52));
    if m > core::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let mut term = t;
    let mut sum = 0.0f64;
    let mut k = 0;
    while k < 12 {
        sum += term / (2 * k + 1) as f64;
        term *= t2;
        k += 1;
    }
    2.0 * sum + e as f64 * core::f64::consts::LN_2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_matches_std_on_the_unit_interval() {
        for i in 1..=10_000 {
            let x = i as f64 / 10_000.0;
            let want = x.ln();
            assert!(
                (ln_f64(x) - want).abs() <= 1e-15 * want.abs().max(1.0),
                "{x}"
            );
        }
        assert!((ln_f64(1e-300) - 1e-300f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn draws_are_standard_normal_and_seeded() {
        let mut s = NoiseStream::for_sample(7, 0);
        let n = 200_000;
        let (mut sum, mut sq, mut beyond2) = (0.0f64, 0.0f64, 0usize);
        for _ in 0..n {
            let v = s.normal() as f64;
            sum += v;
            sq += v * v;
            beyond2 += (v.abs() > 2.0) as usize;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
        // P(|z| > 2) = 0.0455.
        assert!((beyond2 as f64 / n as f64 - 0.0455).abs() < 0.003);
        let (mut a, mut b) = ([0f32; 9], [0f32; 9]);
        NoiseStream::for_sample(7, 3).fill(&mut a);
        NoiseStream::for_sample(7, 3).fill(&mut b);
        assert_eq!(a, b);
        NoiseStream::for_sample(7, 4).fill(&mut b);
        assert_ne!(a, b);
    }
}
