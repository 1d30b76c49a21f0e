//! AVX2 int8 dot products.
//!
//! `vpmaddubsw` multiplies unsigned by signed bytes; with `|x|` as the unsigned operand and
//! `sign(w, x)` as the signed one, each product equals `w · x` and a pair sum is at most
//! `2 · 128 · 127 = 32512`, so the int16 saturation never triggers and the result is exact.
//!
//! Like the AVX-512 kernel, one row group (8 outputs, one sequential weight stream in the blob's
//! layout) at a time, with a software prefetch ahead in the stream.

use super::Epilogue;
use crate::blob::{REQUANT_ENTRY_LEN, ROW_ALIGN, ROW_GROUP};
use core::arch::x86_64::*;

/// How far ahead of the current piece the weight stream is prefetched (bytes).
const PREFETCH_AHEAD: usize = 4096;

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

/// Hint the cache to fetch the line at `p`. Never faults and never dereferences in the Rust
/// sense, so any address (computed with `wrapping_add`, possibly past the slice) is fine.
#[inline]
#[target_feature(enable = "avx2")]
fn prefetch(p: *const u8) {
    _mm_prefetch::<_MM_HINT_T0>(p.cast());
}

#[inline]
#[target_feature(enable = "avx2")]
fn hsum(v: __m256i) -> i32 {
    let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s)
}

/// Lane sums of 8 vectors: element `r` of the result is the sum of the 8 lanes of `v[r]`.
#[inline]
#[target_feature(enable = "avx2")]
fn reduce8(v: [__m256i; 8]) -> __m256i {
    // hadd pairs neighbours: after three rounds each lane holds a partial sum of one vector,
    // 128-bit lane 0 for the low halves and lane 1 for the high halves.
    let a = _mm256_hadd_epi32(v[0], v[1]);
    let b = _mm256_hadd_epi32(v[2], v[3]);
    let c = _mm256_hadd_epi32(v[4], v[5]);
    let d = _mm256_hadd_epi32(v[6], v[7]);
    let ab = _mm256_hadd_epi32(a, b); // [0,1,2,3 | 0,1,2,3] partials
    let cd = _mm256_hadd_epi32(c, d); // [4,5,6,7 | 4,5,6,7]
    let lo = _mm256_permute2x128_si256::<0x20>(ab, cd); // low halves: [0..3 | 4..7]
    let hi = _mm256_permute2x128_si256::<0x31>(ab, cd); // high halves
    _mm256_add_epi32(lo, hi)
}

/// `acc + w · x` for 32 bytes, pair sums widened to int32.
///
/// # Safety
/// `w` must be valid for reads of 32 bytes.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn step(acc: __m256i, w: *const u8, xa: __m256i, xv: __m256i) -> __m256i {
    // SAFETY: guaranteed by the caller.
    let wv = unsafe { load(w) };
    let p = _mm256_maddubs_epi16(xa, _mm256_sign_epi8(wv, xv));
    _mm256_add_epi32(acc, _mm256_madd_epi16(p, _mm256_set1_epi16(1)))
}

/// See [`super::VerifiedKernel::dot_rows`] (`epilogue` `None`) and
/// [`super::VerifiedKernel::dense`] (here `w` holds exactly `out.len()` rows).
///
/// # Panics
/// Unless `stride % 64 == 0`, `w.len() == out.len() · stride`, `x.len() ≥ stride` and the
/// epilogue's `bias.len() ≥ 4 · out.len()`, `requant.len() ≥ 8 · out.len()` (these make every
/// load below in bounds).
#[target_feature(enable = "avx2")]
pub(super) fn dense(
    w: &[u8],
    stride: usize,
    x: &[i8],
    epilogue: Option<Epilogue<'_>>,
    out: &mut [i32],
) {
    assert!(stride.is_multiple_of(ROW_ALIGN) && w.len() == out.len() * stride);
    assert!(x.len() >= stride);
    if let Some(e) = &epilogue {
        assert!(e.bias.len() >= 4 * out.len() && e.requant.len() >= REQUANT_ENTRY_LEN * out.len());
    }
    let xp = x.as_ptr().cast::<u8>();
    let columns = stride / ROW_ALIGN;
    let full = out.len() / ROW_GROUP;
    let z = _mm256_setzero_si256();
    for g in 0..full {
        // SAFETY (all loads in this group): group `g` occupies bytes `8g · stride ..
        // 8(g + 1) · stride ≤ w.len()`, as `columns · 8` pieces of 64 bytes read in order by `p`;
        // the `x` loads end within `stride ≤ x.len()`.
        let mut p = unsafe { w.as_ptr().add(g * ROW_GROUP * stride) };
        let mut acc = [z; ROW_GROUP];
        for c in 0..columns {
            for half in [0, 32] {
                // SAFETY: see above.
                let xv = unsafe { load(xp.add(c * ROW_ALIGN + half)) };
                let xa = _mm256_abs_epi8(xv);
                for (r, a) in acc.iter_mut().enumerate() {
                    if half == 0 {
                        prefetch(p.wrapping_add(r * ROW_ALIGN + PREFETCH_AHEAD));
                    }
                    // SAFETY: see above.
                    *a = unsafe { step(*a, p.add(r * ROW_ALIGN + half), xa, xv) };
                }
            }
            // SAFETY: at most one past the group's end, which is within or one past `w`.
            p = unsafe { p.add(ROW_GROUP * ROW_ALIGN) };
        }
        let mut sums = reduce8(acc);
        if let Some(e) = &epilogue {
            let o = g * ROW_GROUP;
            // SAFETY: outputs `o .. o + 8 ≤ out.len()`: 32 bytes of `bias` from `4o` and 64 bytes
            // of `requant` from `8o`, within the lengths asserted above.
            sums = unsafe {
                let b = load(e.bias.as_ptr().add(4 * o));
                let rq = e.requant.as_ptr().add(REQUANT_ENTRY_LEN * o);
                requant8(_mm256_add_epi32(sums, b), rq, e.lo, e.hi)
            };
        }
        let mut group = [0i32; ROW_GROUP];
        // SAFETY: `group` is 32 writable bytes.
        unsafe { _mm256_storeu_si256(group.as_mut_ptr().cast(), sums) };
        out[g * ROW_GROUP..(g + 1) * ROW_GROUP].copy_from_slice(&group);
    }
    // The last, partial group (`rows < 8`): its pieces are `[column][row]` with `rows` rows.
    let first = full * ROW_GROUP;
    let rows = out.len() - first;
    for r in 0..rows {
        let mut a = z;
        for c in 0..columns {
            for half in [0, 32] {
                // SAFETY: piece (c, r) of the partial group starts at `first · stride + (c · rows
                // + r) · 64` and ends within `first · stride + rows · stride = w.len()`; the `x`
                // load ends within `stride ≤ x.len()`.
                unsafe {
                    let xv = load(xp.add(c * ROW_ALIGN + half));
                    let piece = w
                        .as_ptr()
                        .add(first * stride + (c * rows + r) * ROW_ALIGN + half);
                    a = step(a, piece, _mm256_abs_epi8(xv), xv);
                }
            }
        }
        out[first + r] = hsum(a);
    }
    if let Some(e) = &epilogue {
        let (b, rq) = (
            &e.bias[4 * first..],
            &e.requant[REQUANT_ENTRY_LEN * first..],
        );
        super::portable::requantise(&mut out[first..], b, rq, e.lo, e.hi);
    }
}

/// `clamp((s · m + 2^(sh-1)) >> sh, lo, hi)` for 4 int64 lanes: `s` in the low dword of each
/// lane of `s64`, `(m, sh)` the little-endian (multiplier, shift) pair of each lane of `rq`.
/// Exactly [`crate::fixed_point::Requant::apply_clamped`]; AVX2 has no arithmetic 64-bit shift,
/// so it is a logical shift of `v ^ sign(v)` with the sign put back (`⌊v / 2^k⌋` for `v < 0`
/// is `!(!v >> k)`).
#[inline]
#[target_feature(enable = "avx2")]
fn requant4(s64: __m256i, rq: __m256i, lo: __m256i, hi: __m256i) -> __m256i {
    let prod = _mm256_mul_epi32(s64, rq);
    let sh = _mm256_srli_epi64::<32>(rq);
    let one = _mm256_set1_epi64x(1);
    let half = _mm256_sllv_epi64(one, _mm256_sub_epi64(sh, one));
    let v = _mm256_add_epi64(prod, half);
    let sign = _mm256_cmpgt_epi64(_mm256_setzero_si256(), v);
    let r = _mm256_xor_si256(_mm256_srlv_epi64(_mm256_xor_si256(v, sign), sh), sign);
    let r = _mm256_blendv_epi8(r, lo, _mm256_cmpgt_epi64(lo, r));
    _mm256_blendv_epi8(r, hi, _mm256_cmpgt_epi64(r, hi))
}

/// [`requant4`] for 8 int32 sums `s`, with their 8 (multiplier, shift) pairs at `rq`.
///
/// # Safety
/// `rq` must be valid for reads of 64 bytes.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn requant8(s: __m256i, rq: *const u8, lo: i32, hi: i32) -> __m256i {
    let (lo, hi) = (
        _mm256_set1_epi64x(i64::from(lo)),
        _mm256_set1_epi64x(i64::from(hi)),
    );
    let s_lo = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(s));
    let s_hi = _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(s));
    // SAFETY: guaranteed by the caller.
    let (rq_lo, rq_hi) = unsafe { (load(rq), load(rq.add(32))) };
    let r_lo = requant4(s_lo, rq_lo, lo, hi);
    let r_hi = requant4(s_hi, rq_hi, lo, hi);
    // The low dwords of r_lo's and r_hi's lanes, [a0 a1 b0 b1 | a2 a3 b2 b3] after the shuffle,
    // then put in order [a0 a1 a2 a3 b0 b1 b2 b3].
    let mixed = _mm256_castps_si256(_mm256_shuffle_ps::<0b10_00_10_00>(
        _mm256_castsi256_ps(r_lo),
        _mm256_castsi256_ps(r_hi),
    ));
    _mm256_permute4x64_epi64::<0b11_01_10_00>(mixed)
}

/// See [`super::VerifiedKernel::requantise`].
///
/// # Panics
/// Unless `bias.len() ≥ 4 · acc.len()` and `requant.len() ≥ 8 · acc.len()` (these make every
/// load below in bounds).
#[target_feature(enable = "avx2")]
pub(super) fn requantise(acc: &mut [i32], bias: &[u8], requant: &[u8], lo: i32, hi: i32) {
    let n = acc.len();
    assert!(bias.len() >= 4 * n && requant.len() >= REQUANT_ENTRY_LEN * n);
    let mut o = 0;
    while o + 8 <= n {
        // SAFETY: outputs `o .. o + 8 ≤ n`: 32 bytes of `acc` and `bias` from `4o`, 64 bytes of
        // `requant` from `8o`, all within the lengths asserted above.
        unsafe {
            let a = _mm256_loadu_si256(acc.as_ptr().add(o).cast());
            let b = load(bias.as_ptr().add(4 * o));
            let rq = requant.as_ptr().add(REQUANT_ENTRY_LEN * o);
            let r = requant8(_mm256_add_epi32(a, b), rq, lo, hi);
            _mm256_storeu_si256(acc.as_mut_ptr().add(o).cast(), r);
        }
        o += 8;
    }
    super::portable::requantise(&mut acc[o..], &bias[4 * o..], &requant[8 * o..], lo, hi);
}
