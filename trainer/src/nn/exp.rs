//! A branch-free `exp` that the compiler can vectorise.
//!
//! `f32::exp` is a call into libm that LLVM cannot vectorise; in the probe it was 30% of a PPO step. These
//! versions use only multiplies, adds, a clamp and integer bit operations, so a loop over a slice compiles
//! to SIMD code.
//!
//! Method: write `x = n·ln 2 + r` with `n = round(x / ln 2)` and `|r| <= ln 2 / 2` (Cody–Waite reduction with
//! `ln 2` split in two so `n·LN2_HI` is exact), evaluate `e^r` by its degree-7 Taylor polynomial (truncation
//! error `< (ln2/2)^8 / 8! ≈ 5e-9` relative), and multiply by `2^n` built directly in the exponent bits.
//! Inputs are clamped to `[-87.3, 88.3]`, so the result is always a normal float: below `-87.3` it returns
//! `≈ 1.2e-38` rather than a subnormal or zero, and above `88.3` it returns `≈ 2.1e38` rather than infinity.
//! NaN stays NaN.

// The arithmetic is the runtime's (`unidex_runtime::diffusion::{exp_f32, expm1_f32}`, plain f32
// operations, `no_std`), so the trainer's activations and the runtime's diffusion sampler share
// one implementation; these wrappers keep the inlining that lets slice loops vectorise.

/// `e^x` with a relative error below `2e-7` on `[-87.3, 88.3]` (the tests check it against `f64::exp`).
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    unidex_runtime::diffusion::exp_f32(x)
}

/// `e^x - 1`, accurate in relative terms near zero too (where `fast_exp(x) - 1` would cancel): for
/// `|x| < ln2/2` it is the polynomial alone; elsewhere `2^n·(e^r - 1) + (2^n - 1)`. Same clamp as
/// [`fast_exp`], so it returns `≈ -1` for very negative `x`.
#[inline(always)]
pub fn fast_expm1(x: f32) -> f32 {
    unidex_runtime::diffusion::expm1_f32(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The clamp of the implementation.
    const MIN_X: f32 = -87.3;
    const MAX_X: f32 = 88.3;

    fn sweep() -> impl Iterator<Item = f32> {
        (0..=200_000).map(|i| MIN_X + (MAX_X - MIN_X) * (i as f32 / 200_000.0))
    }

    #[test]
    fn fast_exp_is_within_2e7_relative_of_f64_exp() {
        let mut worst = 0.0f64;
        for x in sweep().chain([-1e-3, -1e-7, 0.0, 1e-7, 0.346_57, -0.346_57, 0.5, -20.0]) {
            let want = (x as f64).exp();
            let rel = ((fast_exp(x) as f64 - want) / want).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 2e-7, "worst relative error {worst:e}");
    }

    #[test]
    fn fast_exp_agrees_with_std_exp() {
        // std's f32 exp is itself within ~1 ulp; the two must agree to a few ulp.
        for x in sweep() {
            let (a, b) = (fast_exp(x), x.exp());
            assert!(((a - b) / b).abs() < 3e-7, "x = {x}: fast {a} vs std {b}");
        }
    }

    #[test]
    fn fast_expm1_is_accurate_near_zero_and_far_from_it() {
        let mut worst = 0.0f64;
        for x in sweep().chain([-1e-6, -3e-4, 1e-6, 3e-4, -0.3, 0.3]) {
            if x == 0.0 {
                continue;
            }
            let want = (x as f64).exp_m1();
            let rel = ((fast_expm1(x) as f64 - want) / want).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 3e-7, "worst relative error {worst:e}");
        assert_eq!(fast_expm1(0.0), 0.0);
    }

    #[test]
    fn fast_exp_clamps_and_keeps_nan() {
        assert!(fast_exp(-1000.0) > 0.0 && fast_exp(-1000.0) < 2e-38);
        assert!(fast_exp(1000.0).is_finite() && fast_exp(1000.0) > 1e38);
        assert!(fast_exp(f32::NAN).is_nan());
        assert_eq!(fast_expm1(-1000.0), -1.0);
    }
}
