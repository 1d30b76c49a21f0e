//! Clustering of task features: K-Means with k-means++ seeding on faer, GeoClustering (UniDexGrasp++
//! sec. 4.2, Algorithm 1) with the random and category-label baselines of its ablation (Tables 8 and 9),
//! and the clustering file a GiGSL stage keeps in its run folder.
//!
//! Determinism: row chunks of a fixed size are reduced in row order and combined in chunk order, so a fit
//! gives the same bits for a seed on any number of threads (on one CPU feature level).
mod clustering_file;
mod geo_clustering;
mod kmeans;

pub use clustering_file::{CLUSTERING_FORMAT, CLUSTERING_VERSION};
pub use geo_clustering::{ClusterMethod, Clustering, FitSummary, GeoClusteringConfig};
pub use kmeans::{kmeans, kmeans_from, nearest_centre, squared_distance, KMeans, KMeansConfig};
