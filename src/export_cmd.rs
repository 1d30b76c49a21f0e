//! `unidex export`: a run's actor → int8 policy blob + golden vectors.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use unidex_sim::objects::Split;
use unidex_trainer::export::{calibration_observations, golden_vectors, ExportSpec};
use unidex_trainer::train::{load_hand, RunDir};

/// The golden-vector file written beside `blob`: `policy.udx` → `policy.golden.json`.
pub fn golden_path(blob: &Path) -> PathBuf {
    let stem = blob
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "policy".into());
    blob.with_file_name(format!("{stem}.golden.json"))
}

/// Runs `unidex export`.
pub fn export(run: &Path, out: &Path, episodes: usize) -> Result<()> {
    let dir = RunDir::new(run);
    let (cfg, mut ac, state) = dir
        .load_policy()
        .with_context(|| format!("--run {}", run.display()))?;
    let model = load_hand(&cfg)?;
    let mut set = cfg
        .tasks
        .build(Split::Train, &dir.config_path().display().to_string())?;
    if let Some(mut ae) = unidex_trainer::train::load_encoder(&cfg, &dir)? {
        set.features = Some(unidex_trainer::train::task_features(
            &mut ae,
            &cfg,
            model.clone(),
            &set,
            unidex_trainer::nn::Par::Seq,
        )?);
    }
    let rows = calibration_observations(&mut ac, &cfg.env, model.clone(), &set, episodes, 5)?;
    let spec = ExportSpec::new(&ac, &cfg.env, &model, rows.concat());
    let blob = spec.blob()?;
    // Golden inputs: every 8th calibration row (they cover approach, grasp and lift).
    let inputs: Vec<Vec<f32>> = rows.iter().step_by(8).cloned().collect();
    let golden = golden_vectors(&mut ac, &spec, &blob, &inputs)?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    unidex_trainer::train::run_dir::write_atomic(out, &blob)?;
    let gp = golden_path(out);
    let json = serde_json::to_vec_pretty(&golden)?;
    unidex_trainer::train::run_dir::write_atomic(&gp, &json)?;
    println!(
        "{}: {} bytes, iteration {} of {}; {} golden vectors in {}; max |int8 − f32| = {:.4} of the half-range",
        out.display(),
        blob.len(),
        state.iteration,
        run.display(),
        inputs.len(),
        gp.display(),
        golden.max_abs_error
    );
    Ok(())
}
