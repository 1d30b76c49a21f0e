//! Stage 1, geometry: the point-cloud autoencoder trained on first-frame clouds of sampled training
//! tasks and frozen (sec. 4.2), and `z = E(P_{t=0})` of every training task, which fills the
//! observation's geometry slot and is the clustering and curriculum feature.
//!
//! Files: `checkpoints/epoch-NNNNNN/` (the autoencoder with its Adam and the fit's RNG after each
//! epoch, the newest kept, so a killed fit resumes exactly), `metrics.jsonl` (the mean training
//! Chamfer distance of each epoch), `encoder.safetensors` (the frozen encoder) and `z.safetensors`
//! (`z`, F32 `[tasks, 64]`).

use crate::safetensors_bytes::serialize_sorted;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use faer::Par;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use unidex_sim::observation::GEOMETRY_DIM;

use super::stage_env::{stages_dir, Ran, StageEnv};
use super::StageResult;
use crate::geometry::{AeConfig, AeFit, PointCloudAe};
use crate::nn::{load_checkpoint, save_checkpoint, Adam};
use crate::train::run_dir::{io, write_atomic, RngState};
use crate::train::{sample_clouds, task_features, Progress, RunDir};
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

/// The non-tensor part of an autoencoder checkpoint.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FitState {
    epoch: usize,
    rng: RngState,
    curve: Vec<f64>,
}

fn checkpoints(dir: &Path) -> PathBuf {
    dir.join("checkpoints")
}

/// The newest complete autoencoder checkpoint in the stage folder `dir`.
fn latest_fit(dir: &Path) -> Result<Option<PathBuf>> {
    let d = checkpoints(dir);
    if !d.exists() {
        return Ok(None);
    }
    let mut best: Option<(usize, PathBuf)> = None;
    for e in std::fs::read_dir(&d).map_err(io(&d))? {
        let e = e.map_err(io(&d))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(k) = name.strip_prefix("epoch-").and_then(|k| k.parse().ok()) {
            if best.as_ref().is_none_or(|(b, _)| k > *b) {
                best = Some((k, e.path()));
            }
        }
    }
    Ok(best.map(|(_, p)| p))
}

/// Writes the fit after `fit.epoch` epochs as one folder (temporary name, then renamed) and
/// deletes the older ones.
fn save_fit(dir: &Path, ae: &PointCloudAe, fit: &AeFit, cfg: &AeConfig) -> Result<()> {
    let d = checkpoints(dir);
    let fin = d.join(format!("epoch-{:06}", fit.epoch));
    let tmp = d.join(format!(".tmp-epoch-{:06}", fit.epoch));
    for p in [&tmp, &fin] {
        if p.exists() {
            std::fs::remove_dir_all(p).map_err(io(p))?;
        }
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let threads = rayon::current_num_threads();
    save_checkpoint(
        &tmp.join("ae.safetensors"),
        ae,
        Some(&fit.adam),
        cfg,
        threads,
    )?;
    let state = FitState {
        epoch: fit.epoch,
        rng: RngState::of(&fit.rng),
        curve: fit.curve.clone(),
    };
    let json = serde_json::to_vec_pretty(&state).expect("serialises");
    write_atomic(&tmp.join("fit.json"), &json)?;
    std::fs::rename(&tmp, &fin).map_err(io(&fin))?;
    for e in std::fs::read_dir(&d).map_err(io(&d))? {
        let p = e.map_err(io(&d))?.path();
        if p != fin
            && p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("epoch-"))
        {
            std::fs::remove_dir_all(&p).map_err(io(&p))?;
        }
    }
    Ok(())
}

/// Loads the checkpoint folder `ckpt` into `ae`; returns the fit to continue.
fn load_fit(ckpt: &Path, ae: &mut PointCloudAe, cfg: &AeConfig) -> Result<AeFit> {
    let mut adam = Adam::new(cfg.learning_rate);
    load_checkpoint(&ckpt.join("ae.safetensors"), ae, Some(&mut adam))?;
    let p = ckpt.join("fit.json");
    let bytes = std::fs::read(&p).map_err(io(&p))?;
    let st: FitState = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
        path: p.clone(),
        message: format!("not a valid autoencoder fit state: {e}"),
    })?;
    Ok(AeFit {
        epoch: st.epoch,
        adam,
        rng: st.rng.restore(&p)?,
        curve: st.curve,
    })
}

/// Trains (or loads) the encoder, an epoch at a time from the newest checkpoint, and writes every
/// training task's `z`. The stop point counts epochs.
pub(crate) fn run(env: &mut StageEnv, par: Par) -> Result<Ran> {
    let shared = env.shared;
    let (cfg, train) = (&shared.cfg, &shared.train);
    let ae_cfg = &cfg.geometry.ae;
    let path = env.dir.join("encoder.safetensors");
    let mut ae = PointCloudAe::new(ae_cfg);
    if path.exists() {
        load_checkpoint(&path, &mut ae, None)?;
    } else {
        let log = RunDir::new(&env.dir);
        let mut fit = AeFit::new(ae_cfg);
        match latest_fit(&env.dir)? {
            Some(ckpt) => {
                fit = load_fit(&ckpt, &mut ae, ae_cfg)?;
                env.progress
                    .message(&format!("autoencoder resumed at epoch {}", fit.epoch));
            }
            None => env.progress.message(&format!(
                "training the point-cloud autoencoder on {} clouds for {} epochs",
                cfg.geometry.samples.clamp(1, train.tasks.len()),
                ae_cfg.epochs
            )),
        }
        log.truncate_metrics(fit.epoch)?;
        let clouds = sample_clouds(cfg, shared.model.clone(), train)?;
        while fit.epoch < ae_cfg.epochs {
            let chamfer = ae.fit_epoch(&clouds, ae_cfg, &mut fit, par);
            log.append_metrics(&serde_json::json!({ "iteration": fit.epoch, "chamfer": chamfer }))?;
            save_fit(&env.dir, &ae, &fit, ae_cfg)?;
            if fit.epoch < ae_cfg.epochs && env.should_stop(fit.epoch) {
                return Ok(Ran::Stopped);
            }
        }
        save_checkpoint(&path, &ae, None, ae_cfg, rayon::current_num_threads())?;
    }
    let z = task_features(&mut ae, cfg, shared.model.clone(), train, par)?;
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
    let meta = BTreeMap::from([("format".to_string(), "unidex-task-features".to_string())]);
    let data =
        serialize_sorted([("z", view)], &meta).map_err(|e| TrainError::CorruptCheckpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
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
