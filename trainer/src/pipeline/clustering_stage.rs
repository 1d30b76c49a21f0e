//! Stage 2, clustering: the training tasks split into `N_clu` specialist clusters by
//! GeoClustering (K-Means on `z`, Algorithm 1) or one of the Table 9 baselines, and each task's
//! online assignment (the nearest centre for GeoClustering).
//!
//! Files: `clusters.json` (the [`Clustering`], readable) and `assignment.json` (the cluster of
//! every training task, in task order).

use std::path::Path;

use serde::{Deserialize, Serialize};
use unidex_sim::observation::GEOMETRY_DIM;

use super::stage_env::{Ran, StageEnv};
use super::{ClusterChoice, StageResult};
use crate::cluster::{Clustering, GeoClusteringConfig};
use crate::tasks::TaskSet;
use crate::train::run_dir::write_atomic;
use crate::train::Progress;
use crate::{Result, TrainError};

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct AssignmentFile {
    /// Cluster of each training task.
    cluster: Vec<usize>,
}

/// Per task, an id of its object's category: the rank of the category name among the set's
/// distinct names (sorted).
pub(crate) fn category_ids(set: &TaskSet) -> Vec<u32> {
    let mut names: Vec<&str> = set.objects.iter().map(|o| o.category.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    set.tasks
        .iter()
        .map(|t| {
            let c = set.objects[t.object].category.as_str();
            names.binary_search(&c).expect("listed") as u32
        })
        .collect()
}

/// Makes the clustering of the training tasks and their online assignment.
pub(crate) fn run(env: &mut StageEnv) -> Result<Ran> {
    let p = env.pipeline();
    let train = &env.shared.train;
    let z = train.features.as_deref().expect("geometry stage done");
    let gc = GeoClusteringConfig {
        n_clusters: p.n_clusters,
        seed: env.seed,
        ..Default::default()
    };
    let field = |e: TrainError| match e {
        TrainError::Cluster(message) => TrainError::Config {
            source_name: env.shared.source.clone(),
            field: "pipeline.n_clusters".into(),
            message: format!(
                "{message} (the run has {} training tasks)",
                train.tasks.len()
            ),
        },
        e => e,
    };
    let (clustering, _) = match p.cluster {
        ClusterChoice::Geo => Clustering::geo(z, GEOMETRY_DIM, &gc),
        ClusterChoice::Random => Clustering::random(z, GEOMETRY_DIM, &gc),
        ClusterChoice::Category => Clustering::category_label(&category_ids(train), &gc),
    }
    .map_err(field)?;
    let ids = category_ids(train);
    let cluster = (0..train.tasks.len())
        .map(|t| match clustering.method {
            crate::cluster::ClusterMethod::CategoryLabel => clustering.assign_category(ids[t]),
            _ => clustering.assign(&z[t * GEOMETRY_DIM..(t + 1) * GEOMETRY_DIM]),
        })
        .collect::<Result<Vec<usize>>>()?;
    let mut sizes = vec![0; p.n_clusters];
    for &c in &cluster {
        sizes[c] += 1;
    }
    clustering.save(&env.dir.join("clusters.json"))?;
    let json = serde_json::to_vec(&AssignmentFile { cluster }).expect("serialises");
    write_atomic(&env.dir.join("assignment.json"), &json)?;
    env.progress
        .message(&format!("{:?} clusters of {sizes:?} tasks", p.cluster));
    Ok(Ran::Done(StageResult::Clustering {
        method: p.cluster,
        sizes,
    }))
}

/// The cluster of each of the `tasks` training tasks, written by the clustering stage in `dir`.
pub(crate) fn load_assignment(dir: &Path, tasks: usize, clusters: usize) -> Result<Vec<usize>> {
    let path = dir.join("assignment.json");
    let bytes = std::fs::read(&path).map_err(|source| TrainError::Io {
        path: path.clone(),
        source,
    })?;
    let f: AssignmentFile = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
        path: path.clone(),
        message: format!("not a valid assignment file: {e}"),
    })?;
    if f.cluster.len() != tasks || f.cluster.iter().any(|&c| c >= clusters) {
        return Err(TrainError::RunDir {
            path,
            message: format!("expected {tasks} clusters below {clusters}"),
        });
    }
    Ok(f.cluster)
}
