//! The geometry stage of a run: the point-cloud autoencoder trained on `P_{t=0}` of sampled tasks
//! (UniDexGrasp++ sec. 4.2), frozen, and the 64-d feature `z` of every task that fills the
//! observation's geometry slot.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use faer::Par;
use serde::{Deserialize, Serialize};
use unidex_sim::hand::HandModel;
use unidex_sim::observation::GEOMETRY_DIM;
use unidex_sim::task::{Task, TaskObject};

use super::{RunDir, TrainConfig};
use crate::geometry::{object_clouds, AeConfig, PointCloudAe};
use crate::nn::{load_checkpoint, save_checkpoint};
use crate::tasks::TaskSet;
use crate::Result;

/// Whether and how the run computes geometry features.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeometryConfig {
    /// Train (or load) the autoencoder and put `z` into the observations. Default false (the slot
    /// stays zero).
    pub enabled: bool,
    /// `N_sample`: tasks whose first-frame clouds train the autoencoder, taken evenly from the
    /// training tasks (the paper uses 270,000). Default 1,000.
    pub samples: usize,
    /// The autoencoder; its latent (last encoder width) must be 64.
    pub ae: AeConfig,
}

impl Default for GeometryConfig {
    fn default() -> Self {
        GeometryConfig {
            enabled: false,
            samples: 1000,
            ae: AeConfig::default(),
        }
    }
}

/// `RUN/geometry/encoder.safetensors`.
pub fn encoder_path(run: &RunDir) -> PathBuf {
    run.root.join("geometry").join("encoder.safetensors")
}

/// The run's frozen autoencoder: loaded from the run folder when present, else trained on the
/// clouds of `cfg.geometry.samples` training tasks and saved there (atomically) first.
pub fn geometry_encoder(
    cfg: &TrainConfig,
    run: &RunDir,
    model: Arc<HandModel>,
    train: &TaskSet,
    par: Par,
) -> Result<PointCloudAe> {
    let g = &cfg.geometry;
    let path = encoder_path(run);
    let mut ae = PointCloudAe::new(&g.ae);
    if path.exists() {
        load_checkpoint(&path, &mut ae, None)?;
        return Ok(ae);
    }
    let clouds = sample_clouds(cfg, model, train)?;
    ae.fit(&clouds, &g.ae, par);
    let dir = path.parent().expect("has a parent");
    std::fs::create_dir_all(dir).map_err(|source| crate::TrainError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    save_checkpoint(&path, &ae, None, &g.ae, rayon::current_num_threads())?;
    Ok(ae)
}

/// The first-frame object clouds the autoencoder trains on: those of `geometry.samples` training
/// tasks taken evenly from `train` (`N_sample`), flat `[samples · points · 3]`.
pub fn sample_clouds(
    cfg: &TrainConfig,
    model: Arc<HandModel>,
    train: &TaskSet,
) -> Result<Vec<f32>> {
    let g = &cfg.geometry;
    let n = train.tasks.len();
    let k = g.samples.clamp(1, n);
    let tasks: Vec<_> = (0..k).map(|i| train.tasks[i * n / k]).collect();
    object_clouds(&cfg.env, model, train, &tasks, g.ae.points)
}

/// Loads the frozen encoder of a finished or running run (`None` when its config has no geometry);
/// a pipeline run keeps it in its geometry stage's folder.
pub fn load_encoder(cfg: &TrainConfig, run: &RunDir) -> Result<Option<PointCloudAe>> {
    if !cfg.geometry.enabled {
        return Ok(None);
    }
    load_encoder_file(cfg, &encoder_file(cfg, run)).map(Some)
}

/// Where the frozen encoder of a run made by `cfg` is (a pipeline keeps it in its geometry stage).
pub fn encoder_file(cfg: &TrainConfig, run: &RunDir) -> PathBuf {
    match cfg.pipeline {
        Some(_) => crate::pipeline::encoder_path(&run.root),
        None => encoder_path(run),
    }
}

/// The frozen encoder of `cfg.geometry.ae` from the checkpoint at `path` (e.g. the one `unidex
/// export` writes beside a blob).
pub fn load_encoder_file(cfg: &TrainConfig, path: &Path) -> Result<PointCloudAe> {
    let mut ae = PointCloudAe::new(&cfg.geometry.ae);
    load_checkpoint(path, &mut ae, None)?;
    Ok(ae)
}

/// `z = E(P_{t=0})` of every task of `set`, `[tasks, latent]` flat, encoded 64 clouds at a time.
pub fn task_features(
    ae: &mut PointCloudAe,
    cfg: &TrainConfig,
    model: Arc<HandModel>,
    set: &TaskSet,
    par: Par,
) -> Result<Vec<f32>> {
    let clouds = object_clouds(&cfg.env, model, set, &set.tasks, ae.points)?;
    let per = 3 * ae.points;
    let mut out = Vec::with_capacity(set.tasks.len() * ae.latent());
    for chunk in clouds.chunks(64 * per) {
        out.extend_from_slice(ae.encode(chunk, par).as_slice());
    }
    Ok(out)
}

/// `z` of one task `task` on `object` (an episode's, e.g. a rollout's or a trace's): the
/// [`task_features`] of a one-task set.
pub fn one_task_z(
    ae: &mut PointCloudAe,
    cfg: &TrainConfig,
    model: Arc<HandModel>,
    object: &TaskObject,
    task: Task,
    par: Par,
) -> Result<[f32; GEOMETRY_DIM]> {
    let one = TaskSet {
        objects: vec![object.clone()],
        tasks: vec![Task { object: 0, ..task }],
        features: None,
    };
    let z = task_features(ae, cfg, model, &one, par)?;
    Ok(z[..GEOMETRY_DIM].try_into().expect("GEOMETRY_DIM values"))
}
