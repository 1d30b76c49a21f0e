//! Portable int8 dot products: plain loops over 64-byte pieces, which compilers vectorise
//! (integer sums are associative, so any vectorisation gives the same result).

use crate::blob::{REQUANT_ENTRY_LEN, ROW_ALIGN, ROW_GROUP};
use crate::fixed_point::Requant;

/// See [`super::VerifiedKernel::dot_rows`].
pub(super) fn dot_rows(w: &[u8], stride: usize, x: &[i8], out: &mut [i32]) {
    let x = &x[..stride];
    for (group, acc) in w.chunks(ROW_GROUP * stride).zip(out.chunks_mut(ROW_GROUP)) {
        let rows = acc.len();
        acc.fill(0);
        // Storage order: piece column by piece column, row by row (see `blob::weight_index`).
        for (column, xb) in group
            .chunks_exact(ROW_ALIGN * rows)
            .zip(x.chunks_exact(ROW_ALIGN))
        {
            for (wb, s) in column.chunks_exact(ROW_ALIGN).zip(acc.iter_mut()) {
                // i16 products (|w·x| ≤ 127 · 128) summed in i32: the shape of `pmaddwd`.
                let mut block = 0i32;
                for (&a, &b) in wb.iter().zip(xb) {
                    block += i32::from(a as i8 as i16 * b as i16);
                }
                *s += block;
            }
        }
    }
}

/// See [`super::VerifiedKernel::requantise`] (also the SIMD kernels' tail).
pub(super) fn requantise(acc: &mut [i32], bias: &[u8], requant: &[u8], lo: i32, hi: i32) {
    let entries = bias
        .chunks_exact(4)
        .zip(requant.chunks_exact(REQUANT_ENTRY_LEN));
    for (a, (b, r)) in acc.iter_mut().zip(entries) {
        let s = a.wrapping_add(i32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        let rq = Requant {
            multiplier: i32::from_le_bytes([r[0], r[1], r[2], r[3]]),
            shift: u32::from_le_bytes([r[4], r[5], r[6], r[7]]),
        };
        *a = rq.apply_clamped(s, lo, hi);
    }
}
