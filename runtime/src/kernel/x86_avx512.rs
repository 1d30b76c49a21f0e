//! AVX-512 VNNI int8 dot products.
//!
//! `vpdpbusd` multiplies unsigned by signed bytes and adds groups of four into int32 lanes
//! without saturation. The signed × signed product is formed as `|x| · (x < 0 ? -w : w)`,
//! the negation done with a byte mask from the sign bits of `x`; exact since `w ≠ -128`.

use core::arch::x86_64::*;

/// Load 64 bytes at `p`.
///
/// # Safety
/// `p` must be valid for reads of 64 bytes (no alignment needed).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
unsafe fn load(p: *const u8) -> __m512i {
    // SAFETY: guaranteed by the caller.
    unsafe { _mm512_loadu_si512(p.cast()) }
}

#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
/// # Safety
/// `w` must be valid for reads of 64 bytes.
unsafe fn step(acc: __m512i, w: *const u8, xa: __m512i, neg: __mmask64) -> __m512i {
    // SAFETY: guaranteed by the caller.
    let wv = unsafe { load(w) };
    let ws = _mm512_mask_sub_epi8(wv, neg, _mm512_setzero_si512(), wv);
    _mm512_dpbusd_epi32(acc, xa, ws)
}

/// See [`super::VerifiedKernel::dot_rows`].
///
/// # Panics
/// Unless `stride % 64 == 0`, `w.len() ≥ out.len() · stride` and `x.len() ≥ stride` (these make
/// every load below in bounds).
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
pub(super) fn dot_rows(w: &[u8], stride: usize, x: &[i8], out: &mut [i32]) {
    assert!(stride.is_multiple_of(64) && w.len() >= out.len() * stride && x.len() >= stride);
    let xp = x.as_ptr().cast::<u8>();
    let n = out.len();
    let mut o = 0;
    while o < n {
        let rows = (n - o).min(4);
        // SAFETY (all loads): row `o + r < n` starts at `(o + r) · stride` and every offset
        // `c < stride` is a multiple of 64, so each 64-byte load ends within `n · stride ≤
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
        let z = _mm512_setzero_si512();
        let (mut a0, mut a1, mut a2, mut a3) = (z, z, z, z);
        let mut c = 0;
        while c < stride {
            unsafe {
                let xv = load(xp.add(c));
                let xa = _mm512_abs_epi8(xv);
                let neg = _mm512_movepi8_mask(xv);
                a0 = step(a0, r0.add(c), xa, neg);
                a1 = step(a1, r1.add(c), xa, neg);
                a2 = step(a2, r2.add(c), xa, neg);
                a3 = step(a3, r3.add(c), xa, neg);
            }
            c += 64;
        }
        let sums = [
            _mm512_reduce_add_epi32(a0),
            _mm512_reduce_add_epi32(a1),
            _mm512_reduce_add_epi32(a2),
            _mm512_reduce_add_epi32(a3),
        ];
        out[o..o + rows].copy_from_slice(&sums[..rows]);
        o += rows;
    }
}
