//! GeoClustering (UniDexGrasp++ sec. 4.2, Algorithm 1) and the two baselines of its ablation
//! (Table 9: random clustering and category-label clustering; Table 8 varies `N_clu`).
//!
//! GeoClustering splits the task space `T = O × SO(3)` into `N_clu` clusters, one per specialist: sample
//! `N_sample ≈ 270,000` tasks, encode each task's first-frame object point cloud with the frozen encoder
//! (`z = E(P_{t=0})`, 64-d; or the vision backbone's feature `f` for vision specialists), and run K-Means on
//! the features. A task met later goes online to the specialist with the nearest centre `c_j`.
//!
//! A [`Clustering`] is what the GiGSL stage keeps in its run folder ([`Clustering::save`],
//! [`Clustering::load`]): the method, its configuration, the centres and, for the baselines, what they need
//! to assign a task.

use super::kmeans::{kmeans, nearest_centre, KMeansConfig};
use crate::nn::Tensor;
use crate::{Result, TrainError};

/// How tasks are partitioned into specialist clusters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClusterMethod {
    /// K-Means on geometry features `z` (or vision features `f`): the paper's GeoClustering.
    Geo,
    /// Each task to a cluster drawn by a seeded hash of its feature vector: uniform over clusters,
    /// independent of geometry, and stable (the same task always goes to the same specialist). Table 9
    /// "Random".
    Random,
    /// The object categories, sorted by id, divided evenly into `N_clu` contiguous groups ("we evenly
    /// divide all the categories into `N_clu` parts", appendix C); a task goes to its category's group.
    /// Table 9 "Category Label".
    CategoryLabel,
}

/// Settings of a clustering.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GeoClusteringConfig {
    /// Number of clusters `N_clu` (= number of specialists). Default 20, the best value of Table 8.
    pub n_clusters: usize,
    /// Seed of the k-means++ draws (Geo) or of the assignment hash (Random). Default 0.
    pub seed: u64,
    /// Most Lloyd passes of the K-Means. Default 300.
    pub max_iters: usize,
    /// Rows per K-Means work chunk (fixes the reduction order). Default 2,048.
    pub chunk_rows: usize,
}

impl Default for GeoClusteringConfig {
    fn default() -> Self {
        let km = KMeansConfig::default();
        Self {
            n_clusters: km.k,
            seed: km.seed,
            max_iters: km.max_iters,
            chunk_rows: km.chunk_rows,
        }
    }
}

impl GeoClusteringConfig {
    /// The K-Means settings of this clustering.
    pub fn kmeans(&self) -> KMeansConfig {
        KMeansConfig {
            k: self.n_clusters,
            max_iters: self.max_iters,
            seed: self.seed,
            chunk_rows: self.chunk_rows,
        }
    }
}

/// How the sample tasks fell into the clusters when the clustering was made.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitSummary {
    /// Sample tasks per cluster, `[N_clu]`.
    pub sizes: Vec<usize>,
    /// K-Means inertia `Σ ‖z − c_{a(z)}‖²` (squared feature units); 0 for the baselines.
    pub inertia: f64,
    /// Lloyd passes run; 0 for the baselines.
    pub iterations: usize,
    /// Whether the K-Means assignments stopped changing; `true` for the baselines.
    pub converged: bool,
}

/// A partition of the task space into `N_clu` specialist clusters.
#[derive(Clone, Debug, PartialEq)]
pub struct Clustering {
    /// Which method made it.
    pub method: ClusterMethod,
    /// The settings it was made with.
    pub config: GeoClusteringConfig,
    /// Feature dimension `d` (64 for the point-cloud encoder's `z`); 0 for [`ClusterMethod::CategoryLabel`].
    pub dim: usize,
    /// Cluster centres `c_j`, `[N_clu, d]` for [`ClusterMethod::Geo`]; `[0, d]` otherwise.
    pub centres: Tensor,
    /// `(category id, cluster)` for every known category, sorted by id
    /// ([`ClusterMethod::CategoryLabel`] only; empty otherwise).
    pub categories: Vec<(u32, usize)>,
    /// The fit on the sample tasks.
    pub fit: FitSummary,
}

fn check_features(z: &[f32], dim: usize) -> Result<usize> {
    if dim == 0 || !z.len().is_multiple_of(dim) || z.is_empty() {
        return Err(TrainError::Shape {
            what: "GeoClustering features",
            message: format!("{} values are not a non-empty [n, {dim}] matrix", z.len()),
        });
    }
    Ok(z.len() / dim)
}

fn sizes(labels: &[usize], k: usize) -> Vec<usize> {
    let mut n = vec![0; k];
    for &l in labels {
        n[l] += 1;
    }
    n
}

impl Clustering {
    /// GeoClustering (Algorithm 1): K-Means with k-means++ seeding on the features `z`, row-major
    /// `[N_sample, dim]`, into `config.n_clusters` clusters. Returns the clustering and each sample task's
    /// cluster (equal to [`Clustering::assign`] of its feature).
    ///
    /// Errors: a malformed feature matrix ([`TrainError::Shape`]), or the K-Means errors (non-finite
    /// features, fewer distinct features than clusters; [`TrainError::Cluster`]).
    pub fn geo(z: &[f32], dim: usize, config: &GeoClusteringConfig) -> Result<(Self, Vec<usize>)> {
        check_features(z, dim)?;
        let km = kmeans(z, dim, &config.kmeans())?;
        let fit = FitSummary {
            sizes: km.sizes(),
            inertia: km.inertia,
            iterations: km.iterations,
            converged: km.converged,
        };
        let clustering = Self {
            method: ClusterMethod::Geo,
            config: config.clone(),
            dim,
            centres: km.centres,
            categories: Vec::new(),
            fit,
        };
        Ok((clustering, km.assignments))
    }

    /// Random clustering (Table 9 baseline): each task to the cluster given by a seeded hash of its feature
    /// vector's bits ([`ClusterMethod::Random`]). `z` is `[N_sample, dim]`.
    pub fn random(
        z: &[f32],
        dim: usize,
        config: &GeoClusteringConfig,
    ) -> Result<(Self, Vec<usize>)> {
        let n = check_features(z, dim)?;
        if config.n_clusters == 0 {
            return Err(TrainError::Cluster("n_clusters must be positive".into()));
        }
        let mut clustering = Self {
            method: ClusterMethod::Random,
            config: config.clone(),
            dim,
            centres: Tensor::zeros(0, dim),
            categories: Vec::new(),
            fit: FitSummary::default(),
        };
        let labels: Vec<usize> = (0..n)
            .map(|i| clustering.random_cluster(&z[i * dim..(i + 1) * dim]))
            .collect();
        clustering.fit = FitSummary {
            sizes: sizes(&labels, config.n_clusters),
            converged: true,
            ..FitSummary::default()
        };
        Ok((clustering, labels))
    }

    /// Category-label clustering (Table 9 baseline): the distinct ids in `categories` (one per sample task)
    /// are sorted and split evenly into `config.n_clusters` contiguous groups, category number `p` of `C`
    /// going to group `⌊p · N_clu / C⌋` (group sizes differ by at most one category).
    ///
    /// Errors ([`TrainError::Cluster`]): no tasks, or fewer distinct categories than clusters.
    pub fn category_label(
        categories: &[u32],
        config: &GeoClusteringConfig,
    ) -> Result<(Self, Vec<usize>)> {
        let k = config.n_clusters;
        let mut distinct = categories.to_vec();
        distinct.sort_unstable();
        distinct.dedup();
        let c = distinct.len();
        if k == 0 || c < k {
            return Err(TrainError::Cluster(format!(
                "{c} distinct categories cannot be divided into {k} clusters"
            )));
        }
        let table: Vec<(u32, usize)> = distinct
            .iter()
            .enumerate()
            .map(|(p, &id)| (id, p * k / c))
            .collect();
        let mut clustering = Self {
            method: ClusterMethod::CategoryLabel,
            config: config.clone(),
            dim: 0,
            centres: Tensor::zeros(0, 0),
            categories: table,
            fit: FitSummary::default(),
        };
        let labels = categories
            .iter()
            .map(|&id| clustering.assign_category(id))
            .collect::<Result<Vec<_>>>()?;
        clustering.fit = FitSummary {
            sizes: sizes(&labels, k),
            converged: true,
            ..FitSummary::default()
        };
        Ok((clustering, labels))
    }

    /// Number of clusters `N_clu`.
    pub fn n_clusters(&self) -> usize {
        self.config.n_clusters
    }

    /// The cluster (specialist index) of a task with feature `z` (a `d`-vector): the nearest centre, ties
    /// to the lowest index, for [`ClusterMethod::Geo`] (sec. 4.2 "online assignment"); the hash cluster for
    /// [`ClusterMethod::Random`].
    ///
    /// Errors: `z` of the wrong length ([`TrainError::Shape`]), or a category-label clustering, which
    /// assigns by [`Clustering::assign_category`] ([`TrainError::Cluster`]).
    pub fn assign(&self, z: &[f32]) -> Result<usize> {
        if self.method == ClusterMethod::CategoryLabel {
            return Err(TrainError::Cluster(
                "a category-label clustering assigns by category id (assign_category), not by feature"
                    .into(),
            ));
        }
        if z.len() != self.dim {
            return Err(TrainError::Shape {
                what: "Clustering::assign",
                message: format!("a {}-vector for {}-d features", z.len(), self.dim),
            });
        }
        Ok(match self.method {
            ClusterMethod::Geo => nearest_centre(&self.centres, z),
            _ => self.random_cluster(z),
        })
    }

    /// The cluster of a task whose object has category `id` ([`ClusterMethod::CategoryLabel`]).
    ///
    /// Errors ([`TrainError::Cluster`]): another method, or a category not seen when the clustering was made.
    pub fn assign_category(&self, id: u32) -> Result<usize> {
        if self.method != ClusterMethod::CategoryLabel {
            return Err(TrainError::Cluster(format!(
                "a {:?} clustering assigns by feature (assign), not by category",
                self.method
            )));
        }
        self.categories
            .binary_search_by_key(&id, |&(c, _)| c)
            .map(|p| self.categories[p].1)
            .map_err(|_| {
                TrainError::Cluster(format!(
                    "category {id} is not among the {} categories of the clustering",
                    self.categories.len()
                ))
            })
    }

    /// `⌊h · N_clu / 2⁶⁴⌋` for a SplitMix64 hash `h` of the seed and the feature bits.
    fn random_cluster(&self, z: &[f32]) -> usize {
        let mut h = splitmix64(self.config.seed);
        for v in z {
            // +0.0 and -0.0 are the same feature.
            let bits = if *v == 0.0 { 0 } else { v.to_bits() };
            h = splitmix64(h ^ bits as u64);
        }
        ((h as u128 * self.config.n_clusters as u128) >> 64) as usize
    }
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::normal;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn features(n: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n * dim).map(|_| normal(&mut rng) as f32).collect()
    }

    #[test]
    fn geo_clustering_assigns_sample_tasks_to_their_nearest_centre() {
        let z = features(600, 64, 1);
        let cfg = GeoClusteringConfig {
            n_clusters: 20,
            chunk_rows: 100,
            ..Default::default()
        };
        let (c, labels) = Clustering::geo(&z, 64, &cfg).unwrap();
        assert_eq!(c.centres.shape(), [20, 64]);
        assert_eq!(c.fit.sizes.iter().sum::<usize>(), 600);
        assert!(c.fit.sizes.iter().all(|&s| s > 0));
        for (i, x) in z.chunks_exact(64).enumerate() {
            assert_eq!(c.assign(x).unwrap(), labels[i]);
        }
        assert!(matches!(c.assign(&z[..63]), Err(TrainError::Shape { .. })));
        assert!(c.assign_category(3).is_err());
    }

    #[test]
    fn random_clustering_is_seeded_stable_and_roughly_uniform() {
        let z = features(4000, 8, 2);
        let cfg = GeoClusteringConfig {
            n_clusters: 10,
            seed: 5,
            ..Default::default()
        };
        let (c, labels) = Clustering::random(&z, 8, &cfg).unwrap();
        assert_eq!(labels, Clustering::random(&z, 8, &cfg).unwrap().1);
        for (i, x) in z.chunks_exact(8).enumerate() {
            assert_eq!(c.assign(x).unwrap(), labels[i]);
        }
        // 400 expected per cluster; 5 σ ≈ 95.
        assert!(
            c.fit.sizes.iter().all(|&s| (305..=495).contains(&s)),
            "{:?}",
            c.fit.sizes
        );
        let other = Clustering::random(&z, 8, &GeoClusteringConfig { seed: 6, ..cfg })
            .unwrap()
            .1;
        assert!(labels.iter().zip(&other).filter(|(a, b)| a == b).count() < 600);
    }

    #[test]
    fn category_label_clustering_divides_sorted_categories_evenly() {
        // 7 categories (ids unsorted, with gaps) into 3 groups: positions 0-2 → 0, 3-4 → 1, 5-6 → 2.
        let cats = [40, 3, 17, 3, 99, 8, 12, 25, 40, 8];
        let cfg = GeoClusteringConfig {
            n_clusters: 3,
            ..Default::default()
        };
        let (c, labels) = Clustering::category_label(&cats, &cfg).unwrap();
        assert_eq!(
            c.categories,
            vec![(3, 0), (8, 0), (12, 0), (17, 1), (25, 1), (40, 2), (99, 2)]
        );
        assert_eq!(labels, vec![2, 0, 1, 0, 2, 0, 0, 1, 2, 0]);
        assert_eq!(c.fit.sizes, vec![5, 2, 3]);
        assert!(c.assign_category(5).is_err());
        assert!(c.assign(&[0.0]).is_err());
        let err = Clustering::category_label(&[1, 2], &cfg)
            .unwrap_err()
            .to_string();
        assert!(err.contains("2 distinct categories"), "{err}");
    }
}
