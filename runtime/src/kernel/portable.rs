//! Portable int8 dot products: plain loops over 64-byte pieces, which compilers vectorise
//! (integer sums are associative, so any vectorisation gives the same result).

use crate::blob::{ROW_ALIGN, ROW_GROUP};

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
