//! AVX2 int8 dot products.
//!
//! `vpmaddubsw` multiplies unsigned by signed bytes; with `|x|` as the unsigned operand and
//! `sign(w, x)` as the signed one, each product equals `w · x` and a pair sum is at most
//! `2 · 128 · 127 = 32512`, so the int16 saturation never triggers and the result is exact.

use core::arch::x86_64::*;

/// Load 32 bytes at `p`.
///
/// # Safety
/// `p` must be valid for reads of 32 bytes (no alignment needed).
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn load(p: *const u8) -> __m256i {
    // SAFETY: guaranteed by the caller.
    unsafe { _mm256_loadu_si256(p.cast()) }
}

#[inline]
#[target_feature(enable = "avx2")]
fn hsum(v: __m256i) -> i32 {
    let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s)
}

#[inline]
#[target_feature(enable = "avx2")]
/// # Safety
/// `w` must be valid for reads of 32 bytes.
unsafe fn step(acc: __m256i, w: *const u8, xa: __m256i, xv: __m256i) -> __m256i {
    // SAFETY: guaranteed by the caller.
    let wv = unsafe { load(w) };
    let p = _mm256_maddubs_epi16(xa, _mm256_sign_epi8(wv, xv));
    _mm256_add_epi32(acc, _mm256_madd_epi16(p, _mm256_set1_epi16(1)))
}

/// See [`super::VerifiedKernel::dot_rows`].
///
/// # Panics
/// Unless `stride % 32 == 0`, `w.len() ≥ out.len() · stride` and `x.len() ≥ stride` (these make
/// every load below in bounds).
#[target_feature(enable = "avx2")]
pub(super) fn dot_rows(w: &[u8], stride: usize, x: &[i8], out: &mut [i32]) {
    assert!(stride.is_multiple_of(32) && w.len() >= out.len() * stride && x.len() >= stride);
    let xp = x.as_ptr().cast::<u8>();
    let n = out.len();
    let mut o = 0;
    while o < n {
        let rows = (n - o).min(4);
        // SAFETY (all loads): row `o + r < n` starts at `(o + r) · stride` and every offset
        // `c < stride` is a multiple of 32, so each 32-byte load ends within `n · stride ≤
        // w.len()`; the `x` loads end within `stride ≤ x.len()`. Rows past `n` (when fewer than 4
        // remain) alias row `o` and their sums are discarded.
        let r0 = unsafe { w.as_ptr().add(o * stride) };
        let row = |r: usize| {
            if r < rows {
                unsafe { r0.add(r * stride) }
            } else {
                r0
            }
        };
        let (r1, r2, r3) = (row(1), row(2), row(3));
        let z = _mm256_setzero_si256();
        let (mut a0, mut a1, mut a2, mut a3) = (z, z, z, z);
        let mut c = 0;
        while c < stride {
            unsafe {
                let xv = load(xp.add(c));
                let xa = _mm256_abs_epi8(xv);
                a0 = step(a0, r0.add(c), xa, xv);
                a1 = step(a1, r1.add(c), xa, xv);
                a2 = step(a2, r2.add(c), xa, xv);
                a3 = step(a3, r3.add(c), xa, xv);
            }
            c += 32;
        }
        let sums = [hsum(a0), hsum(a1), hsum(a2), hsum(a3)];
        out[o..o + rows].copy_from_slice(&sums[..rows]);
        o += rows;
    }
}
