//! Deterministic parameter initialisation from a seeded ChaCha8 stream.

use super::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// How a weight matrix `[in, out]` (and its bias) is initialised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// A (semi-)orthogonal matrix times `gain`, bias zero: the usual PPO choice (gain `√2` for hidden
    /// layers, `0.01` for the policy head, `1` for the value head).
    Orthogonal {
        /// Multiplier applied to the orthonormal matrix.
        gain: f32,
    },
    /// Weight and bias drawn from `U(-1/√in, 1/√in)` (PyTorch's `nn.Linear` default).
    Uniform,
}

/// A standard-normal sample by the Box–Muller transform (in `f64`).
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1], so ln is finite
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A `[rows, cols]` matrix whose rows (if `rows <= cols`) or columns (otherwise) are orthonormal, times
/// `gain`: Gaussian samples orthonormalised by modified Gram–Schmidt in `f64`, with the sign convention of
/// a QR decomposition with positive diagonal (as `torch.nn.init.orthogonal_` does).
pub fn orthogonal(rows: usize, cols: usize, gain: f32, rng: &mut ChaCha8Rng) -> Tensor {
    let (k, len) = (rows.min(cols), rows.max(cols));
    let mut v: Vec<Vec<f64>> = (0..k)
        .map(|_| (0..len).map(|_| normal(rng)).collect())
        .collect();
    for i in 0..k {
        let (done, rest) = v.split_at_mut(i);
        let vi = &mut rest[0];
        for q in done.iter() {
            let d: f64 = q.iter().zip(vi.iter()).map(|(a, b)| a * b).sum();
            vi.iter_mut().zip(q).for_each(|(a, b)| *a -= d * b);
        }
        let norm = vi.iter().map(|a| a * a).sum::<f64>().sqrt();
        vi.iter_mut().for_each(|a| *a /= norm);
    }
    Tensor::from_fn(rows, cols, |r, c| {
        let x = if rows <= cols { v[r][c] } else { v[c][r] };
        (x * gain as f64) as f32
    })
}

/// A `[rows, cols]` matrix of samples from `U(-bound, bound)`.
pub fn uniform(rows: usize, cols: usize, bound: f32, rng: &mut ChaCha8Rng) -> Tensor {
    Tensor::from_fn(rows, cols, |_, _| (rng.random::<f32>() * 2.0 - 1.0) * bound)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn orthogonal_has_orthonormal_rows_or_columns() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (r, c) in [(4, 9), (9, 4), (6, 6)] {
            let m = orthogonal(r, c, 2.0, &mut rng);
            let (k, by_rows) = (r.min(c), r <= c);
            for i in 0..k {
                for j in 0..k {
                    let d: f64 = (0..r.max(c))
                        .map(|t| {
                            let (a, b) = if by_rows {
                                (m.get(i, t), m.get(j, t))
                            } else {
                                (m.get(t, i), m.get(t, j))
                            };
                            a as f64 * b as f64
                        })
                        .sum();
                    let want = if i == j { 4.0 } else { 0.0 };
                    assert!((d - want).abs() < 1e-5, "[{r}, {c}] entry ({i}, {j}) = {d}");
                }
            }
        }
    }

    #[test]
    fn init_is_a_function_of_the_seed() {
        let a = orthogonal(5, 3, 1.0, &mut ChaCha8Rng::seed_from_u64(1));
        let b = orthogonal(5, 3, 1.0, &mut ChaCha8Rng::seed_from_u64(1));
        let c = orthogonal(5, 3, 1.0, &mut ChaCha8Rng::seed_from_u64(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let u = uniform(3, 3, 0.5, &mut ChaCha8Rng::seed_from_u64(1));
        assert!(u.as_slice().iter().all(|x| x.abs() <= 0.5));
    }
}
