//! Portable int8 dot products: plain loops over the blob's row pieces, which compilers vectorise
//! (integer sums are associative, so any vectorisation gives the same result).

use super::Epilogue;
use crate::blob::{row_len, ROW_ALIGN, ROW_GROUP};
use crate::fixed_point::Requant;

/// `Σ a[i] · b[i]` with i16 products (|w·x| ≤ 127 · 128) summed in i32: the shape of `pmaddwd`.
#[inline(always)]
fn dot(w: &[u8], x: &[i8]) -> i32 {
    let mut s = 0i32;
    for (&a, &b) in w.iter().zip(x) {
        s += i32::from(a as i8 as i16 * b as i16);
    }
    s
}

/// See [`super::VerifiedKernel::dot_rows`] (`w` holds exactly `out.len()` rows).
pub(super) fn dot_rows(w: &[u8], n_in: usize, x: &[i8], out: &mut [i32]) {
    let len = row_len(n_in);
    let full = n_in / ROW_ALIGN * ROW_ALIGN;
    let tail = len - full;
    let x = &x[..len];
    let (x_pieces, x_tail) = x.split_at(full);
    for (group, acc) in w.chunks(ROW_GROUP * len).zip(out.chunks_mut(ROW_GROUP)) {
        let rows = acc.len();
        acc.fill(0);
        // Storage order (see `blob::weight_index`): the full pieces column by column, row by
        // row, then each row's last piece.
        let (pieces, tails) = group.split_at(full * rows);
        for (column, xb) in pieces
            .chunks_exact(ROW_ALIGN * rows)
            .zip(x_pieces.chunks_exact(ROW_ALIGN))
        {
            for (wb, s) in column.chunks_exact(ROW_ALIGN).zip(acc.iter_mut()) {
                *s += dot(wb, xb);
            }
        }
        if tail > 0 {
            for (wb, s) in tails.chunks_exact(tail).zip(acc.iter_mut()) {
                *s += dot(wb, x_tail);
            }
        }
    }
}

/// See [`super::VerifiedKernel::requantise`] (also the SIMD kernels' tail).
pub(super) fn requantise(acc: &mut [i32], e: &Epilogue<'_>) {
    let entries = e
        .bias
        .chunks_exact(4)
        .zip(e.multiplier.chunks_exact(4))
        .zip(e.shift);
    for (a, ((b, m), &sh)) in acc.iter_mut().zip(entries) {
        let s = a.wrapping_add(i32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        let rq = Requant {
            multiplier: i32::from_le_bytes([m[0], m[1], m[2], m[3]]),
            shift: u32::from(sh),
        };
        *a = rq.apply_clamped(s, e.lo, e.hi);
    }
}
