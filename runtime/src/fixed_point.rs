//! Integer requantisation and the one float-to-int rounding rule used by the int8 path.
//!
//! Every kernel and the scalar reference call these functions, so rounding is identical
//! everywhere by construction.

/// Fixed-point multiplier `M ≈ multiplier · 2^-shift` applied to an int32 accumulator.
///
/// `multiplier` is in `[0, 2^31)` (normally `[2^30, 2^31)`, i.e. a Q31 mantissa in `[0.5, 1)`),
/// `shift` is in `1..=62`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Requant {
    /// Integer mantissa of the real multiplier.
    pub multiplier: i32,
    /// Right shift (number of fractional bits of the product).
    pub shift: u32,
}

impl Requant {
    /// Smallest accepted shift.
    pub const MIN_SHIFT: u32 = 1;
    /// Largest accepted shift.
    pub const MAX_SHIFT: u32 = 62;

    /// `round(acc · multiplier / 2^shift)`, ties towards +∞, as an i64 (no overflow for any
    /// `acc: i32` and valid multiplier/shift, since `|acc · multiplier| < 2^62`).
    #[inline(always)]
    #[must_use]
    pub const fn apply(self, acc: i32) -> i64 {
        let prod = acc as i64 * self.multiplier as i64;
        (prod + (1i64 << (self.shift - 1))) >> self.shift
    }

    /// Requantise and saturate to `[lo, hi]`.
    #[inline(always)]
    #[must_use]
    pub const fn apply_clamped(self, acc: i32, lo: i32, hi: i32) -> i32 {
        let v = self.apply(acc);
        if v < lo as i64 {
            lo
        } else if v > hi as i64 {
            hi
        } else {
            v as i32
        }
    }
}

/// Round an f32 to the nearest integer, ties away from zero, then saturate to `[-limit, limit]`.
///
/// NaN maps to 0 (callers reject NaN observations before this; the mapping only keeps the
/// function total). Exact for every finite input: the fractional part `v - trunc(v)` is computed
/// without rounding error.
#[inline(always)]
#[must_use]
pub fn round_saturate(v: f32, limit: i32) -> i32 {
    let l = limit as f32;
    // Clamping first keeps `as i32` far from its saturation and maps ±Inf to ±limit.
    let c = if v > l {
        l
    } else if v < -l {
        -l
    } else if v.is_nan() {
        0.0
    } else {
        v
    };
    let t = c as i32;
    let frac = c - t as f32;
    let r = if frac >= 0.5 {
        t + 1
    } else if frac <= -0.5 {
        t - 1
    } else {
        t
    };
    r.clamp(-limit, limit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_half_away_from_zero_and_saturates() {
        assert_eq!(round_saturate(0.5, 127), 1);
        assert_eq!(round_saturate(-0.5, 127), -1);
        assert_eq!(round_saturate(0.49999997, 127), 0);
        assert_eq!(round_saturate(2.5, 127), 3);
        assert_eq!(round_saturate(1e30, 127), 127);
        assert_eq!(round_saturate(f32::NEG_INFINITY, 127), -127);
        assert_eq!(round_saturate(f32::NAN, 127), 0);
    }

    #[test]
    fn requant_rounds_ties_up() {
        // multiplier/2^shift = 0.5 exactly.
        let r = Requant {
            multiplier: 1 << 30,
            shift: 31,
        };
        assert_eq!(r.apply(3), 2); // 1.5 -> 2
        assert_eq!(r.apply(-3), -1); // -1.5 -> -1
        assert_eq!(r.apply(i32::MIN), -(1 << 30));
        let big = Requant {
            multiplier: i32::MAX,
            shift: 1,
        };
        assert_eq!(
            big.apply(i32::MIN),
            (i32::MIN as i64 * i32::MAX as i64 + 1) >> 1
        );
    }
}
