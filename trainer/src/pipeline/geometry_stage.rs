//! Stage 1, geometry: the point-cloud autoencoder trained on first-frame clouds of sampled training
//! tasks and frozen (sec. 4.2), and `z = E(P_{t=0})` of every training task, which fills the
//! observation's geometry slot and is the clustering and curriculum feature.
//!
//! Files: `encoder.safetensors` (written once trained; a resumed stage loads it instead of training
//! again) and `z.safetensors` (`z`, F32 `[tasks, 64]`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use faer::Par;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use unidex_sim::observation::GEOMETRY_DIM;

use super::stage_env::{stages_dir, Ran, StageEnv};
use super::StageResult;
use crate::train::run_dir::write_atomic;
use crate::train::{encoder_at, task_features, Progress};
use crate::{Result, TrainError};

/// The geometry stage's folder name (it is always the first stage).
pub(crate) const GEOMETRY_STAGE: &str = "001-geometry";

/// The frozen encoder of the pipeline run at `root`.
pub fn encoder_path(root: &Path) -> PathBuf {
    stages_dir(root)
        .join(GEOMETRY_STAGE)
        .join("encoder.safetensors")
}

fn features_path(dir: &Path) -> PathBuf {
    dir.join("z.safetensors")
}

/// Trains (or loads) the encoder and writes every training task's `z`.
pub(crate) fn run(env: &mut StageEnv, par: Par) -> Result<Ran> {
    let shared = env.shared;
    let (cfg, train) = (&shared.cfg, &shared.train);
    let path = env.dir.join("encoder.safetensors");
    env.progress.message(if path.exists() {
        "loading the trained encoder"
    } else {
        "training the point-cloud autoencoder"
    });
    let mut ae = encoder_at(cfg, &path, env.shared.model.clone(), train, par)?;
    if env.should_stop(1) {
        return Ok(Ran::Stopped);
    }
    let z = task_features(&mut ae, cfg, env.shared.model.clone(), train, par)?;
    save_features(&features_path(&env.dir), &z)?;
    Ok(Ran::Done(StageResult::Geometry {
        tasks: train.tasks.len(),
        latent: GEOMETRY_DIM,
    }))
}

fn save_features(path: &Path, z: &[f32]) -> Result<()> {
    let bytes: Vec<u8> = z.iter().flat_map(|v| v.to_le_bytes()).collect();
    let n = z.len() / GEOMETRY_DIM;
    let view = TensorView::new(Dtype::F32, vec![n, GEOMETRY_DIM], &bytes)
        .expect("byte length matches the shape");
    let meta = HashMap::from([("format".to_string(), "unidex-task-features".to_string())]);
    let data = safetensors::tensor::serialize([("z", view)], Some(meta)).map_err(|e| {
        TrainError::CorruptCheckpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    })?;
    write_atomic(path, &data)
}

/// The `z` of the `tasks` training tasks, written by the geometry stage in `dir`.
pub(crate) fn load_features(dir: &Path, tasks: usize) -> Result<Vec<f32>> {
    let path = features_path(dir);
    let data = std::fs::read(&path).map_err(|source| TrainError::Io {
        path: path.clone(),
        source,
    })?;
    let st = SafeTensors::deserialize(&data).map_err(|e| TrainError::CorruptCheckpoint {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    let view = st.tensor("z").map_err(|_| TrainError::CheckpointMismatch {
        path: path.clone(),
        what: "tensor z is missing".into(),
    })?;
    if view.dtype() != Dtype::F32 || view.shape() != [tasks, GEOMETRY_DIM] {
        return Err(TrainError::CheckpointMismatch {
            path,
            what: format!(
                "z is {:?} {:?}, expected F32 [{tasks}, {GEOMETRY_DIM}]",
                view.dtype(),
                view.shape()
            ),
        });
    }
    Ok(view
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}
