//! An evaluation stage: a generalist's mean-action policy on the three splits of Table 1 (train
//! objects with fresh rotations, unseen objects of seen categories, unseen categories). Its train
//! success is what the GiGSL stopping rule compares.
//!
//! Files: `eval.json`, `eval.md`.

use std::path::Path;

use faer::Par;

use super::geometry_stage::encoder_path;
use super::stage_env::{Ran, StageEnv};
use super::StageResult;
use crate::geometry::PointCloudAe;
use crate::nn::load_checkpoint;
use crate::train::run_dir::write_atomic;
use crate::train::{eval_markdown, evaluate_splits, fresh_model, Progress, RunDir};
use crate::Result;

/// Evaluates the policy of the checkpoint folder `policy`.
pub(crate) fn run(env: &mut StageEnv, policy: &Path, par: Par) -> Result<Ran> {
    let cfg = env.cfg();
    env.progress.message(&format!(
        "evaluating {} on the three splits",
        policy.display()
    ));
    let (mut ac, _) = fresh_model(cfg);
    RunDir::load_from(policy, &mut ac, None)?;
    let mut ae = PointCloudAe::new(&cfg.geometry.ae);
    load_checkpoint(&encoder_path(&env.shared.root), &mut ae, None)?;
    let splits = evaluate_splits(
        cfg,
        &mut ac,
        Some(&mut ae),
        &env.shared.train,
        env.shared.model.clone(),
        &env.shared.source,
        par,
    )?;
    write_atomic(&env.dir.join("eval.md"), eval_markdown(&splits).as_bytes())?;
    let json = serde_json::to_vec_pretty(&splits).expect("eval serialises");
    write_atomic(&env.dir.join("eval.json"), &json)?;
    Ok(Ran::Done(StageResult::Eval { splits }))
}
