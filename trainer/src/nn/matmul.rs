//! Matrix products on faer.

use super::Tensor;
use faer::{Accum, MatRef, Par};

/// Whether an operand of [`matmul`] enters the product as stored or transposed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transpose {
    /// Use the matrix as stored.
    No,
    /// Use the transpose of the stored matrix.
    Yes,
}

fn apply(m: &Tensor, t: Transpose) -> MatRef<'_, f32> {
    match t {
        Transpose::No => m.view(),
        Transpose::Yes => m.view().transpose(),
    }
}

/// `dst = op(a) · op(b)` (with [`Accum::Replace`]) or `dst += op(a) · op(b)` (with [`Accum::Add`]), where
/// `op` is the identity or the transpose as `ta`/`tb` say. Shapes: `op(a)` is `[m, k]`, `op(b)` is `[k, n]`,
/// `dst` is `[m, n]`.
///
/// faer computes each output element from the whole `k` range in one thread, so the result does not depend
/// on `par` (the determinism tests pin this down for the network sizes the trainer uses).
///
/// # Panics
/// If the shapes do not agree.
pub fn matmul(
    dst: &mut Tensor,
    accum: Accum,
    a: &Tensor,
    ta: Transpose,
    b: &Tensor,
    tb: Transpose,
    par: Par,
) {
    let (a, b) = (apply(a, ta), apply(b, tb));
    assert_eq!(
        a.ncols(),
        b.nrows(),
        "matmul: inner dimensions {} and {} differ",
        a.ncols(),
        b.nrows()
    );
    assert_eq!(
        dst.shape(),
        [a.nrows(), b.ncols()],
        "matmul: destination {:?} for a [{}, {}] product",
        dst.shape(),
        a.nrows(),
        b.ncols()
    );
    faer::linalg::matmul::matmul(dst.view_mut(), accum, a, b, 1.0f32, par);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filled(rows: usize, cols: usize, seed: u32) -> Tensor {
        let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        Tensor::from_fn(rows, cols, |_, _| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) - 0.5
        })
    }

    #[test]
    fn matmul_matches_naive_for_every_transpose() {
        let a = filled(5, 7, 1);
        let b = filled(7, 3, 2);
        let at = Tensor::from_fn(7, 5, |r, c| a.get(c, r));
        let bt = Tensor::from_fn(3, 7, |r, c| b.get(c, r));
        let mut want = Tensor::zeros(5, 3);
        for i in 0..5 {
            for j in 0..3 {
                let s: f64 = (0..7)
                    .map(|k| a.get(i, k) as f64 * b.get(k, j) as f64)
                    .sum();
                want.row_mut(i)[j] = s as f32;
            }
        }
        for (x, tx, y, ty) in [
            (&a, Transpose::No, &b, Transpose::No),
            (&at, Transpose::Yes, &b, Transpose::No),
            (&a, Transpose::No, &bt, Transpose::Yes),
            (&at, Transpose::Yes, &bt, Transpose::Yes),
        ] {
            let mut got = Tensor::zeros(5, 3);
            matmul(&mut got, Accum::Replace, x, tx, y, ty, Par::Seq);
            for (g, w) in got.as_slice().iter().zip(want.as_slice()) {
                assert!((g - w).abs() < 1e-5, "{g} vs {w}");
            }
            matmul(&mut got, Accum::Add, x, tx, y, ty, Par::Seq);
            for (g, w) in got.as_slice().iter().zip(want.as_slice()) {
                assert!((g - 2.0 * w).abs() < 2e-5, "accumulate: {g} vs {}", 2.0 * w);
            }
        }
    }

    #[test]
    fn matmul_bits_do_not_depend_on_thread_count() {
        // The three products of a Linear layer's step at the benchmark's shapes (batch 512 keeps it quick).
        let x = filled(512, 300, 3);
        let w = filled(300, 1024, 4);
        let dy = filled(512, 1024, 5);
        for (a, ta, b, tb, m, n) in [
            (&x, Transpose::No, &w, Transpose::No, 512, 1024),
            (&x, Transpose::Yes, &dy, Transpose::No, 300, 1024),
            (&dy, Transpose::No, &w, Transpose::Yes, 512, 300),
        ] {
            let mut seq = Tensor::zeros(m, n);
            let mut two = Tensor::zeros(m, n);
            matmul(&mut seq, Accum::Replace, a, ta, b, tb, Par::Seq);
            matmul(&mut two, Accum::Replace, a, ta, b, tb, Par::rayon(2));
            let same = seq
                .as_slice()
                .iter()
                .zip(two.as_slice())
                .all(|(p, q)| p.to_bits() == q.to_bits());
            assert!(
                same,
                "faer product [{m}, {n}] changed bits between 1 and 2 threads"
            );
        }
    }
}
