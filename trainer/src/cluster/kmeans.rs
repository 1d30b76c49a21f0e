//! K-Means (Lloyd's algorithm) with k-means++ seeding: the clustering step of GeoClustering
//! (UniDexGrasp++ sec. 4.2, Algorithm 1 step 3) and of the FPM expert clusters.
//!
//! The objective is the inertia `Σ_i ‖x_i − c_{a(i)}‖²` (squared Euclidean distance in feature units).
//! Seeding is k-means++ (Arthur & Vassilvitskii 2007): the first centre is a uniformly drawn point, each
//! further centre a point drawn with probability `∝ D(x)²`, its squared distance to the nearest centre
//! chosen so far. Lloyd iterations then alternate assignment to the nearest centre and replacement of each
//! centre by the mean of its points, until no assignment changes or `max_iters` passes have run.
//!
//! Work and determinism:
//! - The assignment pass computes `‖x‖² − 2 x·c + ‖c‖²` with the products `X·Cᵀ` on faer ([`matmul`]),
//!   one `[chunk_rows, k]` block at a time, so the extra memory is `O(chunk_rows · k)` per thread.
//! - Row chunks run in parallel on the current rayon pool. Chunk boundaries depend only on
//!   [`KMeansConfig::chunk_rows`], each chunk is reduced sequentially in row order (`f64` sums) and the
//!   per-chunk partial results are combined in chunk order, so results are bit-identical for any thread
//!   count and across runs for a seed (on one CPU feature level, as for the networks).
//! - The returned assignments are recomputed at the end with the exact distance `Σ (x − c)²`
//!   ([`nearest_centre`]), the same function that assigns new vectors online, so [`KMeans::assign`] of a
//!   training row always returns its label. Ties go to the lowest centre index.

use crate::nn::{matmul, Accum, Par, Tensor, Transpose};
use crate::{Result, TrainError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Settings of one K-Means fit.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KMeansConfig {
    /// Number of clusters `k` (GeoClustering's `N_clu`). Default 20 (Table 8 of UniDexGrasp++).
    pub k: usize,
    /// Most Lloyd passes (assignment + update) to run. Default 300 (scikit-learn's default).
    pub max_iters: usize,
    /// Seed of the ChaCha8 stream that draws the k-means++ centres. Default 0.
    pub seed: u64,
    /// Rows per work chunk; fixes the reduction order, so changing it may change the last bits of the
    /// result (the thread count never does). Default 2,048.
    pub chunk_rows: usize,
}

impl Default for KMeansConfig {
    fn default() -> Self {
        Self {
            k: 20,
            max_iters: 300,
            seed: 0,
            chunk_rows: 2048,
        }
    }
}

/// The result of a K-Means fit.
#[derive(Clone, Debug, PartialEq)]
pub struct KMeans {
    /// Cluster centres `[k, d]`, in feature units.
    pub centres: Tensor,
    /// Cluster index of each input row (its nearest centre, ties to the lowest index).
    pub assignments: Vec<usize>,
    /// `Σ_i ‖x_i − c_{a(i)}‖²` over all rows, in squared feature units.
    pub inertia: f64,
    /// Lloyd passes run (assignment passes; when `converged`, the last one changed nothing).
    pub iterations: usize,
    /// Whether the assignments stopped changing within `max_iters` passes.
    pub converged: bool,
}

impl KMeans {
    /// The index of the centre nearest to `x` (a `d`-vector), ties to the lowest index; see
    /// [`nearest_centre`].
    pub fn assign(&self, x: &[f32]) -> usize {
        nearest_centre(&self.centres, x)
    }

    /// Number of rows in each cluster, `[k]`.
    pub fn sizes(&self) -> Vec<usize> {
        let mut n = vec![0; self.centres.rows()];
        for &a in &self.assignments {
            n[a] += 1;
        }
        n
    }
}

/// `Σ_i (a_i − b_i)²` in `f32`, accumulated in eight interleaved lanes that are added in a fixed order
/// (vectorisable, and the same bits on every call).
pub fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let mut lanes = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            let d = x[l] - y[l];
            lanes[l] += d * d;
        }
    }
    for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
        let d = x - y;
        lanes[l] += d * d;
    }
    ((lanes[0] + lanes[4]) + (lanes[1] + lanes[5]))
        + ((lanes[2] + lanes[6]) + (lanes[3] + lanes[7]))
}

/// The row of `centres` (`[k, d]`) nearest to `x` in squared Euclidean distance ([`squared_distance`]),
/// ties to the lowest index. This is the online assignment of GeoClustering: a new task goes to the
/// specialist whose centre `c_j` is nearest to its feature `z` (UniDexGrasp++ sec. 4.2).
///
/// # Panics
/// If `x.len()` differs from `centres.cols()` or `centres` has no rows.
pub fn nearest_centre(centres: &Tensor, x: &[f32]) -> usize {
    assert_eq!(
        x.len(),
        centres.cols(),
        "nearest_centre: a {}-vector for {}-d centres",
        x.len(),
        centres.cols()
    );
    assert!(centres.rows() > 0, "nearest_centre: no centres");
    let mut best = (0, f32::INFINITY);
    for j in 0..centres.rows() {
        let d = squared_distance(x, centres.row(j));
        if d < best.1 {
            best = (j, d);
        }
    }
    best.0
}

/// Clusters the `n` rows of `data` (row-major `[n, dim]`) into `config.k` clusters: k-means++ seeding, then
/// Lloyd iterations ([`kmeans_from`]).
///
/// Errors ([`TrainError::Cluster`]): `dim` or `k` zero, `data.len()` not a multiple of `dim`, a non-finite
/// value, or fewer distinct rows than `k` (k-means++ cannot place `k` distinct centres; the message says
/// how many distinct rows there are).
pub fn kmeans(data: &[f32], dim: usize, config: &KMeansConfig) -> Result<KMeans> {
    let n = check_input(data, dim, config)?;
    let centres = kmeans_plus_plus(data, dim, n, config)?;
    kmeans_from(data, dim, centres, config)
}

fn check_input(data: &[f32], dim: usize, config: &KMeansConfig) -> Result<usize> {
    let bad = |m: String| Err(TrainError::Cluster(m));
    if dim == 0 || config.k == 0 || config.chunk_rows == 0 {
        return bad(format!(
            "dim {dim}, k {} and chunk_rows {} must be positive",
            config.k, config.chunk_rows
        ));
    }
    if !data.len().is_multiple_of(dim) {
        return bad(format!(
            "{} values are not rows of {dim} features",
            data.len()
        ));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return bad(format!(
            "feature {} of row {} is {}",
            i % dim,
            i / dim,
            data[i]
        ));
    }
    let n = data.len() / dim;
    if n < config.k {
        return bad(format!("{n} rows for k = {} clusters", config.k));
    }
    Ok(n)
}

/// k-means++ seeding: `k` distinct rows of `data` as the initial centres `[k, d]`.
fn kmeans_plus_plus(data: &[f32], dim: usize, n: usize, config: &KMeansConfig) -> Result<Tensor> {
    let k = config.k;
    let step = config.chunk_rows * dim;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut centres = Tensor::zeros(k, dim);
    let first = rng.random_range(0..n);
    centres
        .row_mut(0)
        .copy_from_slice(&data[first * dim..(first + 1) * dim]);
    // D(x)² to the nearest chosen centre, exact (so a duplicate of a centre has weight exactly zero).
    let mut d2 = vec![f32::INFINITY; n];
    for j in 1..k {
        let c = centres.row(j - 1).to_vec();
        // Update D² with the newest centre; each chunk's weight is summed in row order in f64.
        let chunk_sums: Vec<f64> = d2
            .par_chunks_mut(config.chunk_rows)
            .zip(data.par_chunks(step))
            .map(|(d2, rows)| {
                let mut sum = 0.0f64;
                for (d, x) in d2.iter_mut().zip(rows.chunks_exact(dim)) {
                    *d = d.min(squared_distance(x, &c));
                    sum += *d as f64;
                }
                sum
            })
            .collect();
        let total: f64 = chunk_sums.iter().sum();
        if !(total > 0.0) {
            return Err(TrainError::Cluster(format!(
                "the {n} rows hold only {j} distinct feature vectors, fewer than k = {k}"
            )));
        }
        // Draw u ∈ [0, total) and walk the cumulative weights: chunk first, then row.
        let u = rng.random::<f64>() * total;
        let (mut acc, mut chunk) = (0.0f64, None);
        for (ci, &s) in chunk_sums.iter().enumerate() {
            if s > 0.0 {
                chunk = Some(ci);
                if u < acc + s {
                    break;
                }
                acc += s;
            }
        }
        let ci = chunk.expect("total > 0, so some chunk has weight");
        let start = ci * config.chunk_rows;
        let end = (start + config.chunk_rows).min(n);
        let mut pick = None;
        let mut acc_row = acc;
        for i in start..end {
            if d2[i] > 0.0 {
                pick = Some(i);
                acc_row += d2[i] as f64;
                if u < acc_row {
                    break;
                }
            }
        }
        let i = pick.expect("the chunk has weight, so some row has weight");
        centres
            .row_mut(j)
            .copy_from_slice(&data[i * dim..(i + 1) * dim]);
    }
    Ok(centres)
}

/// What one row chunk contributes to a Lloyd update.
struct ChunkStats {
    /// `Σ x` per cluster, `[k, d]`, summed in row order.
    sums: Vec<f64>,
    /// Rows per cluster.
    counts: Vec<usize>,
    /// Rows whose label changed.
    changed: usize,
}

/// Lloyd iterations from the given initial `centres` (`[k, dim]`, `k = centres.rows()`; `config.k` and
/// `config.seed` are not used). Warm starts and tests use it directly.
///
/// Each pass assigns every row to its nearest centre (by `‖c‖² − 2 x·c` from the faer product; ties to the
/// lowest index) and replaces each centre by the mean of its rows (`f64` sums in chunk and row order). An
/// empty cluster is re-seeded deterministically: the rows are ranked by exact squared distance to their
/// current centre (largest first, ties to the lowest row index), and each empty cluster, in index order,
/// takes the next-farthest row whose cluster keeps at least one other row; that row moves to it. If no such
/// row is left, the cluster keeps its centre. Stops when a pass changes no assignment or after
/// `config.max_iters` passes.
///
/// Errors as [`kmeans`], and if `centres` is not `[k ≥ 1, dim]` with `k ≤ n`.
pub fn kmeans_from(
    data: &[f32],
    dim: usize,
    mut centres: Tensor,
    config: &KMeansConfig,
) -> Result<KMeans> {
    let k = centres.rows();
    let check = KMeansConfig {
        k,
        ..config.clone()
    };
    let n = check_input(data, dim, &check)?;
    if centres.cols() != dim {
        return Err(TrainError::Shape {
            what: "kmeans_from",
            message: format!("centres {:?} for {dim}-d rows", centres.shape()),
        });
    }
    let rows = config.chunk_rows;
    let step = rows * dim;
    let mut labels = vec![usize::MAX; n];
    let (mut iterations, mut converged) = (0, false);
    while iterations < config.max_iters {
        iterations += 1;
        let c_sq: Tensor = Tensor::from_fn(1, k, |_, j| {
            centres.row(j).iter().map(|v| v * v).sum::<f32>()
        });
        let stats: Vec<ChunkStats> = labels
            .par_chunks_mut(rows)
            .zip(data.par_chunks(step))
            .map_init(
                || (Tensor::zeros(0, 0), Tensor::zeros(0, 0)),
                |(x, xc), (labels, chunk)| {
                    assign_chunk(chunk, dim, &centres, c_sq.as_slice(), labels, x, xc)
                },
            )
            .collect();
        let mut sums = vec![0.0f64; k * dim];
        let mut counts = vec![0usize; k];
        let mut changed = 0;
        for s in &stats {
            for (a, b) in sums.iter_mut().zip(&s.sums) {
                *a += b;
            }
            for (a, b) in counts.iter_mut().zip(&s.counts) {
                *a += b;
            }
            changed += s.changed;
        }
        if changed == 0 {
            converged = true;
            break;
        }
        if counts.contains(&0) {
            reseed_empty(
                data,
                dim,
                &centres,
                &mut labels,
                &mut sums,
                &mut counts,
                rows,
            );
        }
        for j in 0..k {
            if counts[j] == 0 {
                continue;
            }
            let inv = counts[j] as f64;
            for (c, s) in centres.row_mut(j).iter_mut().zip(&sums[j * dim..]) {
                *c = (s / inv) as f32;
            }
        }
    }
    // Final labels by the exact distance (the online rule) and the inertia, summed per chunk in order.
    let inertia_parts: Vec<f64> = labels
        .par_chunks_mut(rows)
        .zip(data.par_chunks(step))
        .map(|(labels, chunk)| {
            let mut sum = 0.0f64;
            for (l, x) in labels.iter_mut().zip(chunk.chunks_exact(dim)) {
                *l = nearest_centre(&centres, x);
                sum += squared_distance(x, centres.row(*l)) as f64;
            }
            sum
        })
        .collect();
    Ok(KMeans {
        centres,
        assignments: labels,
        inertia: inertia_parts.iter().sum(),
        iterations,
        converged,
    })
}

/// Assigns the rows of one chunk to their nearest centres (`argmin_j ‖c_j‖² − 2 x·c_j`, the row's `‖x‖²`
/// being common to all `j`), updates `labels` and returns the chunk's sums and counts. `x` and `xc` are
/// scratch buffers reused across chunks of one thread.
fn assign_chunk(
    chunk: &[f32],
    dim: usize,
    centres: &Tensor,
    c_sq: &[f32],
    labels: &mut [usize],
    x: &mut Tensor,
    xc: &mut Tensor,
) -> ChunkStats {
    let (m, k) = (labels.len(), centres.rows());
    x.resize(m, dim);
    x.as_mut_slice().copy_from_slice(chunk);
    xc.resize(m, k);
    matmul(
        xc,
        Accum::Replace,
        x,
        Transpose::No,
        centres,
        Transpose::Yes,
        Par::Seq,
    );
    let mut stats = ChunkStats {
        sums: vec![0.0; k * dim],
        counts: vec![0; k],
        changed: 0,
    };
    for (i, label) in labels.iter_mut().enumerate() {
        let dots = xc.row(i);
        let mut best = (0, f32::INFINITY);
        for j in 0..k {
            let s = c_sq[j] - 2.0 * dots[j];
            if s < best.1 {
                best = (j, s);
            }
        }
        let j = best.0;
        if *label != j {
            stats.changed += 1;
            *label = j;
        }
        stats.counts[j] += 1;
        for (s, v) in stats.sums[j * dim..(j + 1) * dim].iter_mut().zip(x.row(i)) {
            *s += *v as f64;
        }
    }
    stats
}

/// Moves the farthest rows into the empty clusters (see [`kmeans_from`]), updating labels, sums and counts.
fn reseed_empty(
    data: &[f32],
    dim: usize,
    centres: &Tensor,
    labels: &mut [usize],
    sums: &mut [f64],
    counts: &mut [usize],
    rows: usize,
) {
    let mut dist = vec![0.0f32; labels.len()];
    dist.par_chunks_mut(rows)
        .zip(labels.par_chunks(rows))
        .zip(data.par_chunks(rows * dim))
        .for_each(|((dist, labels), chunk)| {
            for ((d, &l), x) in dist.iter_mut().zip(labels).zip(chunk.chunks_exact(dim)) {
                *d = squared_distance(x, centres.row(l));
            }
        });
    let mut order: Vec<usize> = (0..labels.len()).collect();
    order.sort_by(|&a, &b| dist[b].total_cmp(&dist[a]).then(a.cmp(&b)));
    let mut next = order.into_iter();
    for j in 0..counts.len() {
        if counts[j] != 0 {
            continue;
        }
        let Some(i) = next
            .by_ref()
            .find(|&i| counts[labels[i]] > 1 && dist[i] > 0.0)
        else {
            return;
        };
        let (from, x) = (labels[i], &data[i * dim..(i + 1) * dim]);
        for (s, v) in sums[from * dim..(from + 1) * dim].iter_mut().zip(x) {
            *s -= *v as f64;
        }
        for (s, v) in sums[j * dim..(j + 1) * dim].iter_mut().zip(x) {
            *s = *v as f64;
        }
        counts[from] -= 1;
        counts[j] = 1;
        labels[i] = j;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::normal;

    /// `clusters` planted isotropic Gaussians in `dim` dimensions: means `separation` apart on random axes
    /// (σ = 1), `per` points each, in a shuffled order. Returns the data and each row's planted cluster.
    fn planted(clusters: usize, per: usize, dim: usize, separation: f32) -> (Vec<f32>, Vec<usize>) {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let means: Vec<Vec<f32>> = (0..clusters)
            .map(|_| {
                (0..dim)
                    .map(|_| separation * normal(&mut rng) as f32)
                    .collect()
            })
            .collect();
        let mut truth: Vec<usize> = (0..clusters * per).map(|i| i % clusters).collect();
        for i in (1..truth.len()).rev() {
            truth.swap(i, rng.random_range(0..=i));
        }
        let data = truth
            .iter()
            .flat_map(|&c| {
                let m = &means[c];
                (0..dim)
                    .map(|t| m[t] + normal(&mut rng) as f32)
                    .collect::<Vec<_>>()
            })
            .collect();
        (data, truth)
    }

    fn bits(r: &KMeans) -> (Vec<u32>, Vec<usize>, u64, usize) {
        (
            r.centres.as_slice().iter().map(|v| v.to_bits()).collect(),
            r.assignments.clone(),
            r.inertia.to_bits(),
            r.iterations,
        )
    }

    #[test]
    fn recovers_planted_gaussian_clusters_exactly() {
        let (data, truth) = planted(6, 150, 16, 10.0);
        let cfg = KMeansConfig {
            k: 6,
            chunk_rows: 128,
            ..Default::default()
        };
        let r = kmeans(&data, 16, &cfg).unwrap();
        assert!(r.converged);
        // The partition equals the planted one up to a permutation of labels: a bijection planted → found.
        let mut map = [usize::MAX; 6];
        for (&t, &a) in truth.iter().zip(&r.assignments) {
            assert!(
                map[t] == usize::MAX || map[t] == a,
                "planted cluster {t} split"
            );
            map[t] = a;
        }
        let mut found = map.to_vec();
        found.sort_unstable();
        assert_eq!(
            found,
            (0..6).collect::<Vec<_>>(),
            "two planted clusters merged"
        );
        // Inertia ≈ n · d · σ² for the true partition.
        let expect = (6 * 150 * 16) as f64;
        assert!(
            (r.inertia / expect - 1.0).abs() < 0.1,
            "inertia {}",
            r.inertia
        );
    }

    #[test]
    fn same_seed_same_bits_for_any_thread_count() {
        let (data, _) = planted(8, 300, 12, 2.0); // overlapping: many Lloyd passes
        let cfg = KMeansConfig {
            k: 5,
            chunk_rows: 100,
            seed: 7,
            ..Default::default()
        };
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| kmeans(&data, 12, &cfg).unwrap())
        };
        let one = run(1);
        assert!(one.iterations > 2, "the test needs several Lloyd passes");
        assert_eq!(bits(&one), bits(&run(1)), "two runs differ");
        assert_eq!(bits(&one), bits(&run(2)), "1 and 2 threads differ");
        assert_eq!(bits(&one), bits(&run(3)), "1 and 3 threads differ");
        let other = kmeans(&data, 12, &KMeansConfig { seed: 8, ..cfg }).unwrap();
        assert_ne!(
            bits(&one).0,
            bits(&other).0,
            "the seed does not reach the seeding"
        );
    }

    #[test]
    fn online_assignment_agrees_with_the_fit() {
        let (data, _) = planted(7, 200, 10, 1.5);
        let cfg = KMeansConfig {
            k: 7,
            chunk_rows: 64,
            ..Default::default()
        };
        let r = kmeans(&data, 10, &cfg).unwrap();
        for (i, x) in data.chunks_exact(10).enumerate() {
            assert_eq!(r.assign(x), r.assignments[i], "row {i}");
        }
        // Each centre is (to rounding) the mean of its rows: the fit is a Lloyd fixed point.
        let sizes = r.sizes();
        for j in 0..7 {
            for t in 0..10 {
                let mean = data
                    .chunks_exact(10)
                    .zip(&r.assignments)
                    .filter(|(_, &a)| a == j)
                    .map(|(x, _)| x[t] as f64)
                    .sum::<f64>()
                    / sizes[j] as f64;
                assert!((r.centres.get(j, t) as f64 - mean).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn ties_go_to_the_lowest_centre() {
        let centres = Tensor::from_vec(3, 2, vec![1.0, 0.0, -1.0, 0.0, 1.0, 0.0]);
        assert_eq!(nearest_centre(&centres, &[0.0, 0.0]), 0);
        assert_eq!(nearest_centre(&centres, &[-0.5, 0.0]), 1);
        assert_eq!(nearest_centre(&centres, &[2.0, 0.0]), 0);
    }

    #[test]
    fn duplicate_points_seed_distinct_centres() {
        // 3 distinct vectors, each repeated many times: k = 3 works and finds them exactly.
        let base = [[0.0f32, 0.0], [5.0, 5.0], [-3.0, 4.0]];
        let data: Vec<f32> = (0..90).flat_map(|i| base[i % 3]).collect();
        let cfg = KMeansConfig {
            k: 3,
            chunk_rows: 16,
            ..Default::default()
        };
        let r = kmeans(&data, 2, &cfg).unwrap();
        assert_eq!(r.inertia, 0.0);
        assert_eq!(r.sizes(), vec![30, 30, 30]);
        let mut got: Vec<[f32; 2]> = (0..3)
            .map(|j| [r.centres.get(j, 0), r.centres.get(j, 1)])
            .collect();
        got.sort_by(|a, b| a[0].total_cmp(&b[0]));
        assert_eq!(got, vec![base[2], base[0], base[1]]);
    }

    #[test]
    fn more_clusters_than_distinct_points_is_a_clear_error() {
        let data: Vec<f32> = (0..40).flat_map(|i| [(i % 2) as f32, 1.0]).collect();
        let cfg = KMeansConfig {
            k: 3,
            ..Default::default()
        };
        let err = kmeans(&data, 2, &cfg).unwrap_err().to_string();
        assert!(
            err.contains("only 2 distinct") && err.contains("k = 3"),
            "{err}"
        );
        let err = kmeans(&data[..4], 2, &cfg).unwrap_err().to_string();
        assert!(err.contains("2 rows for k = 3"), "{err}");
        let mut nan = data.clone();
        nan[7] = f32::NAN;
        let err = kmeans(&nan, 2, &cfg).unwrap_err().to_string();
        assert!(err.contains("feature 1 of row 3 is NaN"), "{err}");
    }

    #[test]
    fn empty_cluster_is_reseeded_from_the_farthest_point() {
        // 1-d points 0, 1, 2, 10; the second centre (100) gets no point, so it takes the row farthest from
        // its centre (10, at distance 81 from centre 1).
        let data = [0.0f32, 1.0, 2.0, 10.0];
        let init = Tensor::from_vec(2, 1, vec![1.0, 100.0]);
        let r = kmeans_from(&data, 1, init, &KMeansConfig::default()).unwrap();
        assert_eq!(r.centres.as_slice(), &[1.0, 10.0]);
        assert_eq!(r.assignments, vec![0, 0, 0, 1]);
        assert!(r.converged);
        assert_eq!(r.inertia, 2.0);
    }
}
