//! Small deterministic float helpers that `core` lacks on stable (`sqrt`, `exp`).
//!
//! Written with plain arithmetic so results are identical on every IEEE-754 platform.

/// Square root of a non-negative f64 (Newton's method from a bit-level first guess).
/// Returns 0 for inputs ≤ 0 or NaN, and +∞ for +∞.
#[must_use]
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
pub fn sqrt_f64(x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return 0.0;
    }
    if x == f64::INFINITY {
        return x;
    }
    // Halving the exponent gives a guess within a factor of 2; Newton doubles the correct bits.
    let mut y = f64::from_bits((x.to_bits() >> 1) + (1023u64 << 51));
    let mut i = 0;
    while i < 8 {
        y = 0.5 * (y + x / y);
        i += 1;
    }
    y
}

/// Correctly rounded square root of an f32 (0 for negative or NaN input).
///
/// On x86_64 this is the SSE `sqrtss` instruction; elsewhere a Newton iteration in f64 followed
/// by an exact correction step, which gives the same correctly rounded result.
#[must_use]
#[inline]
pub fn sqrt_f32(x: f32) -> f32 {
    if x.is_nan() || x <= 0.0 {
        return 0.0;
    }
    #[cfg(target_arch = "x86_64")]
    {
        use core::arch::x86_64::{_mm_cvtss_f32, _mm_set_ss, _mm_sqrt_ss};
        #[allow(unused_unsafe)]
        // SAFETY: SSE is part of the x86_64 baseline; the intrinsics touch no memory.
        unsafe {
            _mm_cvtss_f32(_mm_sqrt_ss(_mm_set_ss(x)))
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        sqrt_f32_soft(x)
    }
}

/// Software correctly rounded f32 square root (used off x86_64, and tested against `sqrtss`).
#[must_use]
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
pub fn sqrt_f32_soft(x: f32) -> f32 {
    if x.is_nan() || x <= 0.0 {
        return 0.0;
    }
    if x == f32::INFINITY {
        return x;
    }
    let xd = x as f64;
    let mut r = sqrt_f64(xd) as f32;
    // f32 × f32 is exact in f64, so these comparisons decide the rounding exactly: pick the
    // candidate whose square is closest to x (ties cannot occur for square roots).
    let err = |c: f32| ((c as f64) * (c as f64) - xd).abs();
    loop {
        let up = f32::from_bits(r.to_bits() + 1);
        let down = f32::from_bits(r.to_bits() - 1);
        if err(up) < err(r) {
            r = up;
        } else if err(down) < err(r) {
            r = down;
        } else {
            return r;
        }
    }
}

/// `e^x` for f64 by range reduction `x = k·ln2 + r`, `|r| ≤ ln2/2`, and a Taylor series in `r`.
/// Accurate to a few ulp; saturates to 0 / +∞ far outside the representable range.
#[must_use]
pub fn exp_f64(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    if x > 709.0 {
        return f64::INFINITY;
    }
    if x < -745.0 {
        return 0.0;
    }
    const LN2: f64 = core::f64::consts::LN_2;
    let kf = x / LN2;
    let k = if kf >= 0.0 {
        (kf + 0.5) as i64
    } else {
        (kf - 0.5) as i64
    };
    let r = x - k as f64 * LN2;
    let mut term = 1.0f64;
    let mut sum = 1.0f64;
    let mut n = 1;
    while n < 24 {
        term *= r / n as f64;
        sum += term;
        n += 1;
    }
    // Multiply by 2^k in two steps so subnormal results do not underflow early.
    let half = k / 2;
    sum * pow2(half) * pow2(k - half)
}

fn pow2(k: i64) -> f64 {
    f64::from_bits(((k + 1023).clamp(0, 2046) as u64) << 52)
}

/// Round half away from zero for an f64 known to fit an i64.
#[must_use]
pub fn round_f64(x: f64) -> f64 {
    if !x.is_finite() || x.abs() >= 4.5e15 {
        return x;
    }
    let t = x as i64 as f64;
    let f = x - t;
    if f >= 0.5 {
        t + 1.0
    } else if f <= -0.5 {
        t - 1.0
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_std_closely() {
        for i in 0..2000 {
            let x = (i as f64 - 1000.0) * 0.013;
            let e = exp_f64(x);
            assert!(((e - x.exp()) / x.exp()).abs() < 1e-14, "exp({x})");
            let s = sqrt_f64(x.abs() * 1e3);
            assert!(
                (s - (x.abs() * 1e3).sqrt()).abs() <= 1e-12 * s.max(1.0),
                "sqrt({x})"
            );
        }
        assert_eq!(sqrt_f64(4.0), 2.0);
        let mut bits = 0x3380_0000u32; // walk f32s from ~6e-8 upwards
        while bits < 0x7F00_0000 {
            let v = f32::from_bits(bits);
            assert_eq!(sqrt_f32(v).to_bits(), v.sqrt().to_bits(), "{v}");
            assert_eq!(sqrt_f32_soft(v).to_bits(), v.sqrt().to_bits(), "{v}");
            bits += 0x0001_2345;
        }
        assert_eq!(round_f64(-2.5), -3.0);
        assert_eq!(round_f64(2.4999), 2.0);
    }
}
