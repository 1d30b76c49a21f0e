//! Element-wise and row-wise loops split across the current rayon pool.
//!
//! Each value is computed by the same arithmetic whichever thread runs its chunk, so these splits
//! never change a bit: they only take the activations, the normalisations and the optimiser off the
//! single thread they ran on while the products used both (the denoiser step's profile: Adam, ELU
//! and LayerNorm were 30% of a one-thread step and ran on one thread of two).

use faer::Par;
use rayon::prelude::*;

/// Values per rayon task of an element-wise loop (64 KiB of `f32`): large enough that a task's
/// overhead is small next to its work, small enough that two threads share a layer's activations.
pub(crate) const CHUNK: usize = 16 * 1024;

/// Whether work of `len` values is split under `par`: not under `Par::Seq`, not within one chunk.
pub(crate) fn splits(par: Par, len: usize) -> bool {
    !matches!(par, Par::Seq) && len > CHUNK
}

/// Rows per rayon task of a row-wise loop over `len` values: 64 rows when [`splits`] says yes,
/// else every row in one task (which rayon runs on the calling thread, in order).
pub(crate) fn rows_per_task(par: Par, len: usize) -> usize {
    if splits(par, len) {
        64
    } else {
        usize::MAX
    }
}

/// `f(chunk)` over `v` in chunks of [`CHUNK`] values, in parallel unless [`splits`] says no.
pub(crate) fn for_each_chunk(v: &mut [f32], par: Par, f: impl Fn(&mut [f32]) + Sync) {
    if splits(par, v.len()) {
        v.par_chunks_mut(CHUNK).for_each(&f);
    } else {
        f(v);
    }
}

/// The `Par` that the current rayon pool gives: `Par::Seq` on one thread, else all of its threads.
/// For code that takes no `Par` argument (the optimiser) but runs inside the trainer's pool.
pub(crate) fn pool_par() -> Par {
    match rayon::current_num_threads() {
        0 | 1 => Par::Seq,
        n => Par::rayon(n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_is_visited_once_split_or_not() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        for len in [0, 5, CHUNK, CHUNK + 1, 3 * CHUNK + 7] {
            for par in [Par::Seq, Par::rayon(2)] {
                let mut v = vec![1.0f32; len];
                pool.install(|| {
                    for_each_chunk(&mut v, par, |c| c.iter_mut().for_each(|x| *x += 1.0))
                });
                assert!(v.iter().all(|&x| x == 2.0), "len {len}, {par:?}");
            }
        }
        assert_eq!(pool.install(pool_par), Par::rayon(2));
    }
}
