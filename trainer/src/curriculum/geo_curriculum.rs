//! GeoCurriculum (UniDexGrasp++ Algorithm 2, eq. 2): nested task sets of growing geometric variety.

use serde::{Deserialize, Serialize};

use crate::cluster::{kmeans, squared_distance, KMeansConfig};
use crate::{Result, TrainError};

/// Level sizes of the curriculum before the last level (which is every training task).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeoCurriculumConfig {
    /// `|C_0|, |C_1|, …` (strictly increasing, starting at 1). Default 1, 300, 900 (appendix A.1: a
    /// 4-level curriculum 1 → 300 → 900 → N_train).
    pub sizes: Vec<usize>,
    /// Seed of the K-Means fits.
    pub seed: u64,
}

impl Default for GeoCurriculumConfig {
    fn default() -> Self {
        GeoCurriculumConfig {
            sizes: vec![1, 300, 900],
            seed: 0,
        }
    }
}

fn err(message: String) -> TrainError {
    TrainError::Cluster(message)
}

/// Index of the row of `members` nearest to `centre` (ties → lowest task index).
fn nearest_member(features: &[f32], dim: usize, members: &[usize], centre: &[f32]) -> usize {
    let mut best = (members[0], f32::INFINITY);
    for &m in members {
        let d = squared_distance(&features[m * dim..(m + 1) * dim], centre);
        if d < best.1 || (d == best.1 && m < best.0) {
            best = (m, d);
        }
    }
    best.0
}

/// Builds the levels `C_0 ⊂ C_1 ⊂ … ⊂ C_L` (task indices, ascending) from the geometry features of the
/// `n` training tasks (`features` row-major `[n, dim]`).
///
/// Level 0 is the task nearest to the centre of all features (GeoClustering with one cluster). Level
/// `l` splits every cluster of level `l − 1` into sub-clusters by K-Means on its members' features —
/// `sizes[l] / sizes[l − 1]` each, the remainder going to the largest clusters, never more than a
/// cluster has members — and takes from every sub-cluster the task nearest to its centre, except that
/// the sub-cluster holding the parent's task keeps that task. So every level contains the previous one
/// and has exactly `sizes[l]` tasks. The last level is all `n` tasks.
pub fn geo_curriculum(
    features: &[f32],
    dim: usize,
    cfg: &GeoCurriculumConfig,
) -> Result<Vec<Vec<usize>>> {
    if dim == 0 || features.is_empty() || !features.len().is_multiple_of(dim) {
        return Err(err(format!(
            "GeoCurriculum: {} feature values are not whole {dim}-d rows",
            features.len()
        )));
    }
    let n = features.len() / dim;
    let s = &cfg.sizes;
    if s.first() != Some(&1) || s.windows(2).any(|w| w[1] <= w[0]) || s.iter().any(|&x| x > n) {
        return Err(err(format!(
            "GeoCurriculum: level sizes {s:?} must start at 1, increase strictly and not exceed the {n} tasks"
        )));
    }
    // Level 0.
    let all: Vec<usize> = (0..n).collect();
    let mut mean = vec![0.0f64; dim];
    for row in features.chunks_exact(dim) {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += *v as f64;
        }
    }
    let centre: Vec<f32> = mean.iter().map(|m| (m / n as f64) as f32).collect();
    // Clusters of the current level: (representative task, members).
    let mut clusters = vec![(nearest_member(features, dim, &all, &centre), all)];
    let mut levels = vec![vec![clusters[0].0]];
    for (l, &size) in s.iter().enumerate().skip(1) {
        // How many sub-clusters each cluster gets.
        let base = size / clusters.len();
        let mut order: Vec<usize> = (0..clusters.len()).collect();
        order.sort_by_key(|&c| (std::cmp::Reverse(clusters[c].1.len()), c));
        let mut parts: Vec<usize> = clusters.iter().map(|c| base.min(c.1.len())).collect();
        let mut left = size - parts.iter().sum::<usize>();
        while left > 0 {
            let before = left;
            for &c in &order {
                if left > 0 && parts[c] < clusters[c].1.len() {
                    parts[c] += 1;
                    left -= 1;
                }
            }
            if left == before {
                return Err(err(format!("GeoCurriculum: level {l} needs {size} tasks")));
            }
        }
        let mut next = Vec::with_capacity(size);
        for (c, (rep, members)) in clusters.iter().enumerate() {
            if parts[c] <= 1 {
                next.push((*rep, members.clone()));
                continue;
            }
            let data: Vec<f32> = members
                .iter()
                .flat_map(|&m| features[m * dim..(m + 1) * dim].iter().copied())
                .collect();
            let fit = kmeans(
                &data,
                dim,
                &KMeansConfig {
                    k: parts[c],
                    seed: cfg.seed ^ ((l as u64) << 40) ^ c as u64,
                    ..Default::default()
                },
            )?;
            for k in 0..parts[c] {
                let sub: Vec<usize> = members
                    .iter()
                    .zip(&fit.assignments)
                    .filter(|(_, &a)| a == k)
                    .map(|(&m, _)| m)
                    .collect();
                if sub.is_empty() {
                    continue;
                }
                let pick = if sub.contains(rep) {
                    *rep
                } else {
                    nearest_member(features, dim, &sub, fit.centres.row(k))
                };
                next.push((pick, sub));
            }
        }
        if next.len() != size {
            return Err(err(format!(
                "GeoCurriculum: level {l} found {} distinct sub-clusters, expected {size} (too many identical features?)",
                next.len()
            )));
        }
        clusters = next;
        let mut level: Vec<usize> = clusters.iter().map(|c| c.0).collect();
        level.sort_unstable();
        levels.push(level);
    }
    levels.push((0..n).collect());
    Ok(levels)
}

/// The object curriculum of UniDexGrasp (the OCL baseline of Table 6): all tasks of one object, then
/// of `similar` objects of its category, then of the whole category, then every task. `object[i]` and
/// `category[i]` are task `i`'s object and category ids; the first object of the first category (in
/// task order) starts.
pub fn object_curriculum(object: &[usize], category: &[usize], similar: usize) -> Vec<Vec<usize>> {
    let n = object.len();
    if n == 0 {
        return vec![Vec::new()];
    }
    let (o0, c0) = (object[0], category[0]);
    let mut objs: Vec<usize> = (0..n)
        .filter(|&i| category[i] == c0)
        .map(|i| object[i])
        .collect();
    objs.dedup();
    objs.sort_unstable();
    objs.dedup();
    let mut chosen: Vec<usize> = vec![o0];
    chosen.extend(
        objs.iter()
            .copied()
            .filter(|&o| o != o0)
            .take(similar.saturating_sub(1)),
    );
    let pick = |f: &dyn Fn(usize) -> bool| (0..n).filter(|&i| f(i)).collect::<Vec<_>>();
    vec![
        pick(&|i| object[i] == o0),
        pick(&|i| chosen.contains(&object[i])),
        pick(&|i| category[i] == c0),
        (0..n).collect(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn features(n: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n * dim)
            .map(|_| crate::nn::normal(&mut rng) as f32)
            .collect()
    }

    #[test]
    fn levels_have_the_specified_sizes_and_are_nested() {
        let (n, dim) = (1200, 8);
        let z = features(n, dim, 5);
        let cfg = GeoCurriculumConfig {
            sizes: vec![1, 30, 90, 400],
            seed: 2,
        };
        let levels = geo_curriculum(&z, dim, &cfg).unwrap();
        let sizes: Vec<usize> = levels.iter().map(Vec::len).collect();
        assert_eq!(sizes, vec![1, 30, 90, 400, n]);
        for w in levels.windows(2) {
            assert!(
                w[0].iter().all(|t| w[1].binary_search(t).is_ok()),
                "not nested"
            );
        }
        // Level 0 is the task nearest to the mean feature.
        let mut mean = vec![0.0f64; dim];
        for r in z.chunks_exact(dim) {
            for (m, v) in mean.iter_mut().zip(r) {
                *m += *v as f64 / n as f64;
            }
        }
        let d = |i: usize| {
            z[i * dim..(i + 1) * dim]
                .iter()
                .zip(&mean)
                .map(|(a, b)| (*a as f64 - b).powi(2))
                .sum::<f64>()
        };
        let best = (0..n).min_by(|&a, &b| d(a).total_cmp(&d(b))).unwrap();
        assert_eq!(levels[0], vec![best]);
        // Deterministic.
        assert_eq!(geo_curriculum(&z, dim, &cfg).unwrap(), levels);
    }

    #[test]
    fn level_one_spreads_over_planted_clusters() {
        // Three far-apart blobs: a 3-task level must take one task from each.
        let dim = 2;
        let mut z = Vec::new();
        for c in 0..3 {
            for i in 0..20 {
                z.extend([
                    c as f32 * 100.0 + (i % 5) as f32 * 0.1,
                    (i / 5) as f32 * 0.1,
                ]);
            }
        }
        let cfg = GeoCurriculumConfig {
            sizes: vec![1, 3],
            seed: 0,
        };
        let levels = geo_curriculum(&z, dim, &cfg).unwrap();
        let blobs: Vec<usize> = levels[1].iter().map(|t| t / 20).collect();
        assert_eq!(blobs, vec![0, 1, 2]);
    }

    #[test]
    fn bad_sizes_are_errors() {
        let z = features(10, 2, 1);
        for sizes in [vec![2, 5], vec![1, 5, 5], vec![1, 11]] {
            let cfg = GeoCurriculumConfig { sizes, seed: 0 };
            assert!(geo_curriculum(&z, 2, &cfg).is_err());
        }
    }

    #[test]
    fn object_curriculum_grows_from_one_object_to_everything() {
        // 4 objects × 2 poses; objects 0-2 in category 0, object 3 in category 1.
        let object = [0, 0, 1, 1, 2, 2, 3, 3];
        let category = [0, 0, 0, 0, 0, 0, 1, 1];
        let l = object_curriculum(&object, &category, 2);
        assert_eq!(l[0], vec![0, 1]);
        assert_eq!(l[1], vec![0, 1, 2, 3]);
        assert_eq!(l[2], vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(l[3], (0..8).collect::<Vec<_>>());
    }
}
