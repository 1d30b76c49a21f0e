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

/// A file beside `blob` with `suffix` after its stem: `policy.udx` → `policy.<suffix>`.
fn beside(blob: &Path, suffix: &str) -> PathBuf {
    let stem = blob
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "policy".into());
    blob.with_file_name(format!("{stem}.{suffix}"))
}

/// The run config written beside `blob` (`policy.run.toml`): what a host needs besides the blob
/// to run it as trained (the geometry feature's settings and the env it was trained in).
pub fn run_config_path(blob: &Path) -> PathBuf {
    beside(blob, "run.toml")
}

/// The frozen point-cloud encoder written beside the blob of a geometry-conditioned run
/// (`policy.encoder.safetensors`, the run's encoder checkpoint as it is).
pub fn encoder_path(blob: &Path) -> PathBuf {
    beside(blob, "encoder.safetensors")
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
    let mut encoder = unidex_trainer::train::load_encoder(&cfg, &dir)?;
    if let Some(ae) = encoder.as_mut() {
        set.features = Some(unidex_trainer::train::task_features(
            ae,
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
    // Everything a host needs to deploy the blob without the run folder: the run's config and,
    // for a geometry-conditioned run, its frozen encoder (the features z are computed from them).
    let rc = run_config_path(out);
    unidex_trainer::train::run_dir::write_atomic(&rc, cfg.to_toml().as_bytes())?;
    if encoder.is_some() {
        let src = unidex_trainer::train::encoder_file(&cfg, &dir);
        let bytes = std::fs::read(&src).with_context(|| format!("reading {}", src.display()))?;
        unidex_trainer::train::run_dir::write_atomic(&encoder_path(out), &bytes)?;
        println!(
            "{}: the frozen point-cloud encoder; {}: the run's config",
            encoder_path(out).display(),
            rc.display()
        );
    }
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
