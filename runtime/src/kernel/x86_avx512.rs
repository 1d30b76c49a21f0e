//! AVX-512 VNNI int8 dot products.
//!
//! `vpdpbusd` multiplies unsigned by signed bytes and adds groups of four into int32 lanes
//! without saturation. The signed × signed product is formed as `|x| · (x < 0 ? -w : w)`,
//! the negation done with a byte mask from the sign bits of `x`; exact since `w ≠ -128`.
//!
//! The weights come in the blob's row groups (`blob::weight_index`): a full group of 8 rows is
//! one sequential stream of 64-byte pieces `[column][row]` followed by the 8 rows' shorter last
//! pieces (masked loads), so each loaded input vector serves 8 accumulators, and the 8 sums are
//! reduced together at the end of the group. A software
//! prefetch [`PREFETCH_AHEAD`] bytes ahead in that stream keeps more L2/L3 misses in flight
//! than the hardware prefetcher alone (it stops at 4 KiB page boundaries).

use super::Epilogue;
use crate::blob::{row_len, row_stride, ROW_ALIGN, ROW_GROUP};
use core::arch::x86_64::*;

/// How far ahead of the current piece the weight stream is prefetched (bytes).
const PREFETCH_AHEAD: usize = 4096;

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

/// Hint the cache to fetch the line at `p`. Never faults and never dereferences in the Rust
/// sense, so any address (computed with `wrapping_add`, possibly past the slice) is fine.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn prefetch(p: *const u8) {
    _mm_prefetch::<_MM_HINT_T0>(p.cast());
}

/// `acc + |x| · (x < 0 ? -w : w)` summed by fours, for the 64 weight bytes at `w`.
///
/// # Safety
/// `w` must be valid for reads of 64 bytes.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
unsafe fn step(acc: __m512i, w: *const u8, xa: __m512i, neg: __mmask64) -> __m512i {
    // SAFETY: guaranteed by the caller.
    let wv = unsafe { load(w) };
    let ws = _mm512_mask_sub_epi8(wv, neg, _mm512_setzero_si512(), wv);
    _mm512_dpbusd_epi32(acc, xa, ws)
}

/// [`step`] for a row's last piece: only the bytes selected by `m` are loaded, the rest are 0.
///
/// # Safety
/// `w` must be valid for reads of the bytes selected by `m` (masked-off bytes are not accessed).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
unsafe fn step_masked(
    acc: __m512i,
    w: *const u8,
    m: __mmask64,
    xa: __m512i,
    neg: __mmask64,
) -> __m512i {
    // SAFETY: guaranteed by the caller.
    let wv = unsafe { _mm512_maskz_loadu_epi8(m, w.cast()) };
    let ws = _mm512_mask_sub_epi8(wv, neg, _mm512_setzero_si512(), wv);
    _mm512_dpbusd_epi32(acc, xa, ws)
}

/// Fold 512 → 256 bits pairwise: lanes 0-7 hold partial sums of `a`, lanes 8-15 of `b`.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn fold(a: __m512i, b: __m512i) -> __m512i {
    let lo = _mm512_shuffle_i64x2::<0b01_00_01_00>(a, b);
    let hi = _mm512_shuffle_i64x2::<0b11_10_11_10>(a, b);
    _mm512_add_epi32(lo, hi)
}

/// Fold two [`fold`] results: 128-bit lane `k` holds 4 partial sums of the `k`-th vector.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn fold2(a: __m512i, b: __m512i) -> __m512i {
    let lo = _mm512_shuffle_i64x2::<0b10_00_10_00>(a, b);
    let hi = _mm512_shuffle_i64x2::<0b11_01_11_01>(a, b);
    _mm512_add_epi32(lo, hi)
}

/// Lane sums of 8 vectors: element `r` of the result is the sum of the 16 lanes of `v[r]`.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn reduce8(v: [__m512i; 8]) -> __m256i {
    let t0 = fold2(fold(v[0], v[1]), fold(v[2], v[3]));
    let t1 = fold2(fold(v[4], v[5]), fold(v[6], v[7]));
    // Within each 128-bit lane k: [t0₀+t0₂, t1₀+t1₂, t0₁+t0₃, t1₁+t1₃], then add the halves:
    // lane 4k = sum of v[k], lane 4k + 1 = sum of v[4 + k].
    let c = _mm512_add_epi32(_mm512_unpacklo_epi32(t0, t1), _mm512_unpackhi_epi32(t0, t1));
    let d = _mm512_add_epi32(c, _mm512_shuffle_epi32::<0b01_00_11_10>(c));
    let idx = _mm512_setr_epi32(0, 4, 8, 12, 1, 5, 9, 13, 0, 0, 0, 0, 0, 0, 0, 0);
    _mm512_castsi512_si256(_mm512_permutexvar_epi32(idx, d))
}

/// A row of `n_in` inputs stored as `len = row_len(n_in)` bytes: its whole 64-byte pieces
/// (`columns`, `full = 64 · columns` bytes), the bytes of its last piece (`tail`: 0, or a
/// multiple of 4 up to 64) and the byte mask that selects them.
#[inline]
fn pieces(n_in: usize, len: usize) -> (usize, usize, usize, __mmask64) {
    let columns = n_in / ROW_ALIGN;
    let full = columns * ROW_ALIGN;
    let tail = len - full;
    let mask = if tail == 0 {
        0
    } else {
        u64::MAX >> (64 - tail)
    };
    (columns, full, tail, mask)
}

/// See [`super::VerifiedKernel::dot_rows`] (`epilogue` `None`) and
/// [`super::VerifiedKernel::dense`] (here `w` holds exactly `out.len()` rows).
///
/// # Panics
/// Unless `1 ≤ n_in`, `w.len() == out.len() · row_len(n_in)`, `x.len() ≥ row_stride(n_in)` and
/// the epilogue covers `out.len()` outputs (these make every load below in bounds).
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
pub(super) fn dense(
    w: &[u8],
    n_in: usize,
    x: &[i8],
    epilogue: Option<&Epilogue<'_>>,
    out: &mut [i32],
) {
    let len = row_len(n_in);
    assert!(n_in >= 1 && w.len() == out.len() * len && x.len() >= row_stride(n_in));
    if let Some(e) = epilogue {
        assert!(e.covers(out.len()));
    }
    let xp = x.as_ptr().cast::<u8>();
    let (columns, full, tail, tail_mask) = pieces(n_in, len);
    // The input's last piece, used by every row that has a tail: when `tail > 0`,
    // `row_stride(n_in) = full + 64 ≤ x.len()`, so the load is in bounds. The rows' last
    // pieces are loaded masked to their `tail` bytes (a masked load costs what a plain one
    // does here, and touches one cache line fewer when the piece does not cross one).
    let (x_tail, neg_tail) = if tail > 0 {
        // SAFETY: see above.
        let xv = unsafe { load(xp.add(full)) };
        (_mm512_abs_epi8(xv), _mm512_movepi8_mask(xv))
    } else {
        (_mm512_setzero_si512(), 0)
    };
    // `a` plus the products of a row's last piece, the `tail` bytes at offset `at` of `w`.
    // Callers pass the offset of a row's last piece, so `at + tail ≤ w.len()`.
    let last_piece = |a: __m512i, at: usize| -> __m512i {
        debug_assert!(at + tail <= w.len());
        // SAFETY: the `tail` bytes from `at` are within `w`, and `tail_mask` selects exactly
        // those.
        unsafe { step_masked(a, w.as_ptr().add(at), tail_mask, x_tail, neg_tail) }
    };
    let groups = out.len() / ROW_GROUP;
    let z = _mm512_setzero_si512();
    for g in 0..groups {
        // SAFETY (all loads in this group): group `g` occupies bytes `8g · len .. 8(g + 1) · len
        // ≤ w.len()`: `columns · 8` pieces of 64 bytes read in order by `p`, then 8 last pieces
        // of `tail` bytes; the `x` loads end within `full ≤ x.len()`.
        let mut p = unsafe { w.as_ptr().add(g * ROW_GROUP * len) };
        let mut acc = [z; ROW_GROUP];
        for c in 0..columns {
            // SAFETY: see above.
            let xv = unsafe { load(xp.add(c * ROW_ALIGN)) };
            let xa = _mm512_abs_epi8(xv);
            let neg = _mm512_movepi8_mask(xv);
            for (r, a) in acc.iter_mut().enumerate() {
                prefetch(p.wrapping_add(r * ROW_ALIGN + PREFETCH_AHEAD));
                // SAFETY: see above.
                *a = unsafe { step(*a, p.add(r * ROW_ALIGN), xa, neg) };
            }
            // SAFETY: at most at the group's end, which is within or one past `w`.
            p = unsafe { p.add(ROW_GROUP * ROW_ALIGN) };
        }
        if tail > 0 {
            // The rows' last pieces follow the full pieces: offset `8g · len + 8 · full`.
            let at = g * ROW_GROUP * len + ROW_GROUP * full;
            for (r, a) in acc.iter_mut().enumerate() {
                prefetch(p.wrapping_add(r * tail + PREFETCH_AHEAD));
                *a = last_piece(*a, at + r * tail);
            }
        }
        let mut sums = reduce8(acc);
        if let Some(e) = epilogue {
            let o = g * ROW_GROUP;
            // SAFETY: outputs `o .. o + 8 ≤ out.len()`: 32 bytes of `bias` and `multiplier` from
            // `4o`, 8 bytes of `shift` from `o`, within the lengths asserted above.
            sums = unsafe {
                let b = _mm256_loadu_si256(e.bias.as_ptr().add(4 * o).cast());
                let m = _mm256_loadu_si256(e.multiplier.as_ptr().add(4 * o).cast());
                let sh = _mm_loadl_epi64(e.shift.as_ptr().add(o).cast());
                let s64 = _mm512_cvtepi32_epi64(_mm256_add_epi32(sums, b));
                let lo = _mm512_set1_epi64(i64::from(e.lo));
                let hi = _mm512_set1_epi64(i64::from(e.hi));
                requant8(
                    s64,
                    _mm512_cvtepi32_epi64(m),
                    _mm512_cvtepu8_epi64(sh),
                    lo,
                    hi,
                )
            };
        }
        let mut group = [0i32; ROW_GROUP];
        // SAFETY: `group` is 32 writable bytes.
        unsafe { _mm256_storeu_si256(group.as_mut_ptr().cast(), sums) };
        out[g * ROW_GROUP..(g + 1) * ROW_GROUP].copy_from_slice(&group);
    }
    // The last, partial group (`rows < 8`): its full pieces are `[column][row]` with `rows`
    // rows, then the rows' last pieces.
    let first = groups * ROW_GROUP;
    let rows = out.len() - first;
    let base = first * len;
    for r in 0..rows {
        let mut a = z;
        for c in 0..columns {
            // SAFETY: piece (c, r) of the partial group starts at `base + (c · rows + r) · 64`
            // and ends within `base + rows · full ≤ w.len()`; the `x` load ends within
            // `full ≤ x.len()`.
            unsafe {
                let xv = load(xp.add(c * ROW_ALIGN));
                let piece = w.as_ptr().add(base + (c * rows + r) * ROW_ALIGN);
                a = step(a, piece, _mm512_abs_epi8(xv), _mm512_movepi8_mask(xv));
            }
        }
        if tail > 0 {
            // Row `r`'s last piece: the `tail` bytes from `base + rows · full + r · tail`.
            a = last_piece(a, base + rows * full + r * tail);
        }
        out[first + r] = _mm512_reduce_add_epi32(a);
    }
    if let Some(e) = epilogue {
        super::portable::requantise(&mut out[first..], &e.starting_at(first));
    }
}

/// [`dense`] without an epilogue for two input vectors at once: `out0 = W · x0`,
/// `out1 = W · x1`. Each weight piece is loaded once for both (16 accumulators per row group),
/// which saves a load and a prefetch per piece and input; the sums are exact, so the result is
/// that of two [`dense`] calls bit for bit. A last, partial row group goes through [`dense`].
///
/// # Panics
/// Unless `1 ≤ n_in`, `w.len() == out0.len() · row_len(n_in)`, `out1.len() == out0.len()` and
/// `x0.len(), x1.len() ≥ row_stride(n_in)` (these make every load below in bounds).
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
pub(super) fn dot_rows2(
    w: &[u8],
    n_in: usize,
    x0: &[i8],
    x1: &[i8],
    out0: &mut [i32],
    out1: &mut [i32],
) {
    let len = row_len(n_in);
    let n = out0.len();
    assert!(
        n_in >= 1
            && w.len() == n * len
            && out1.len() == n
            && x0.len() >= row_stride(n_in)
            && x1.len() >= row_stride(n_in)
    );
    let (xp0, xp1) = (x0.as_ptr().cast::<u8>(), x1.as_ptr().cast::<u8>());
    let (columns, full, tail, tail_mask) = pieces(n_in, len);
    let z = _mm512_setzero_si512();
    // The inputs' last pieces (when `tail > 0`, `row_stride(n_in) = full + 64 ≤ x.len()`).
    let last = |xp: *const u8| -> (__m512i, __mmask64) {
        if tail > 0 {
            // SAFETY: see above.
            let xv = unsafe { load(xp.add(full)) };
            (_mm512_abs_epi8(xv), _mm512_movepi8_mask(xv))
        } else {
            (z, 0)
        }
    };
    let ((xt0, nt0), (xt1, nt1)) = (last(xp0), last(xp1));
    let groups = n / ROW_GROUP;
    for g in 0..groups {
        // SAFETY (all loads in this group): as in `dense`, group `g` occupies bytes
        // `8g · len .. 8(g + 1) · len ≤ w.len()`; the `x` loads end within `full`.
        let mut p = unsafe { w.as_ptr().add(g * ROW_GROUP * len) };
        let (mut a0, mut a1) = ([z; ROW_GROUP], [z; ROW_GROUP]);
        for c in 0..columns {
            // SAFETY: see above.
            let (xv0, xv1) =
                unsafe { (load(xp0.add(c * ROW_ALIGN)), load(xp1.add(c * ROW_ALIGN))) };
            let (xa0, xa1) = (_mm512_abs_epi8(xv0), _mm512_abs_epi8(xv1));
            let (n0, n1) = (_mm512_movepi8_mask(xv0), _mm512_movepi8_mask(xv1));
            for r in 0..ROW_GROUP {
                prefetch(p.wrapping_add(r * ROW_ALIGN + PREFETCH_AHEAD));
                // SAFETY: see above.
                let wv = unsafe { load(p.add(r * ROW_ALIGN)) };
                let w0 = _mm512_mask_sub_epi8(wv, n0, z, wv);
                let w1 = _mm512_mask_sub_epi8(wv, n1, z, wv);
                a0[r] = _mm512_dpbusd_epi32(a0[r], xa0, w0);
                a1[r] = _mm512_dpbusd_epi32(a1[r], xa1, w1);
            }
            // SAFETY: at most at the group's end, which is within or one past `w`.
            p = unsafe { p.add(ROW_GROUP * ROW_ALIGN) };
        }
        if tail > 0 {
            let at = g * ROW_GROUP * len + ROW_GROUP * full;
            for r in 0..ROW_GROUP {
                let o = at + r * tail;
                // SAFETY: row `r`'s last piece is the `tail` bytes from `o`, within `w`;
                // `tail_mask` selects exactly those.
                let wv = unsafe { _mm512_maskz_loadu_epi8(tail_mask, w.as_ptr().add(o).cast()) };
                let w0 = _mm512_mask_sub_epi8(wv, nt0, z, wv);
                let w1 = _mm512_mask_sub_epi8(wv, nt1, z, wv);
                a0[r] = _mm512_dpbusd_epi32(a0[r], xt0, w0);
                a1[r] = _mm512_dpbusd_epi32(a1[r], xt1, w1);
            }
        }
        let mut group = [0i32; ROW_GROUP];
        // SAFETY: `group` is 32 writable bytes.
        unsafe { _mm256_storeu_si256(group.as_mut_ptr().cast(), reduce8(a0)) };
        out0[g * ROW_GROUP..(g + 1) * ROW_GROUP].copy_from_slice(&group);
        // SAFETY: as above.
        unsafe { _mm256_storeu_si256(group.as_mut_ptr().cast(), reduce8(a1)) };
        out1[g * ROW_GROUP..(g + 1) * ROW_GROUP].copy_from_slice(&group);
    }
    let first = groups * ROW_GROUP;
    if first < n {
        // The partial group's rows are laid out as a group of their own: `dense` on them.
        let rest = &w[first * len..];
        dense(rest, n_in, x0, None, &mut out0[first..]);
        dense(rest, n_in, x1, None, &mut out1[first..]);
    }
}

/// `clamp((s · m + 2^(sh-1)) >> sh, lo, hi)` for 8 int64 lanes: `s`, `m` and `sh` in the low
/// dword of each lane of `s64`, `m64` and `sh64`. Exactly
/// [`crate::fixed_point::Requant::apply_clamped`]: the product of two int32 values is exact in
/// int64, and `|s · m| < 2^62` leaves room for the rounding term.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn requant8(s64: __m512i, m64: __m512i, sh64: __m512i, lo: __m512i, hi: __m512i) -> __m256i {
    let prod = _mm512_mul_epi32(s64, m64);
    let one = _mm512_set1_epi64(1);
    let half = _mm512_sllv_epi64(one, _mm512_sub_epi64(sh64, one));
    let r = _mm512_srav_epi64(_mm512_add_epi64(prod, half), sh64);
    _mm512_cvtepi64_epi32(_mm512_min_epi64(_mm512_max_epi64(r, lo), hi))
}

/// See [`super::VerifiedKernel::requantise`].
///
/// # Panics
/// Unless the epilogue covers `acc.len()` outputs (this makes every load below in bounds).
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
pub(super) fn requantise(acc: &mut [i32], e: &Epilogue<'_>) {
    let n = acc.len();
    assert!(e.covers(n));
    let (vlo, vhi) = (
        _mm512_set1_epi64(i64::from(e.lo)),
        _mm512_set1_epi64(i64::from(e.hi)),
    );
    let mut o = 0;
    while o + 16 <= n {
        // SAFETY: outputs `o .. o + 16 ≤ n`: 64 bytes of `acc`, `bias` and `multiplier` from
        // `4o`, 16 bytes of `shift` from `o`, all within the lengths asserted above.
        unsafe {
            let a = _mm512_loadu_si512(acc.as_ptr().add(o).cast());
            let b = _mm512_loadu_si512(e.bias.as_ptr().add(4 * o).cast());
            let m = _mm512_loadu_si512(e.multiplier.as_ptr().add(4 * o).cast());
            let sh = _mm_loadu_si128(e.shift.as_ptr().add(o).cast());
            let s = _mm512_add_epi32(a, b);
            let s_lo = _mm512_cvtepi32_epi64(_mm512_castsi512_si256(s));
            let s_hi = _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64::<1>(s));
            let m_lo = _mm512_cvtepi32_epi64(_mm512_castsi512_si256(m));
            let m_hi = _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64::<1>(m));
            let sh_lo = _mm512_cvtepu8_epi64(sh);
            let sh_hi = _mm512_cvtepu8_epi64(_mm_srli_si128::<8>(sh));
            let r_lo = requant8(s_lo, m_lo, sh_lo, vlo, vhi);
            let r_hi = requant8(s_hi, m_hi, sh_hi, vlo, vhi);
            let r = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(r_lo), r_hi);
            _mm512_storeu_si512(acc.as_mut_ptr().add(o).cast(), r);
        }
        o += 16;
    }
    super::portable::requantise(&mut acc[o..], &e.starting_at(o));
}
