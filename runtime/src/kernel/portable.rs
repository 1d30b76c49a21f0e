//! Portable int8 dot products: plain loops over 64-byte blocks, which compilers vectorise
//! (integer sums are associative, so any vectorisation gives the same result).

/// See [`super::VerifiedKernel::dot_rows`].
pub(super) fn dot_rows(w: &[u8], stride: usize, x: &[i8], out: &mut [i32]) {
    let x = &x[..stride];
    for (row, acc) in w.chunks_exact(stride).zip(out.iter_mut()) {
        let mut s = 0i32;
        for (wb, xb) in row.chunks_exact(64).zip(x.chunks_exact(64)) {
            // i16 products (|w·x| ≤ 127 · 128) summed in i32: the shape of `pmaddwd`.
            let mut block = 0i32;
            for (&a, &b) in wb.iter().zip(xb) {
                block += i32::from(a as i8 as i16 * b as i16);
            }
            s += block;
        }
        *acc = s;
    }
}
