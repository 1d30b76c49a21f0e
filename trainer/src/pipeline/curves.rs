//! The learning curves of pipeline runs against each run's cumulative env steps, in the layout of
//! UniDexGrasp++ Fig. 4 (one curve per variant): the training success of the stages' own rollouts
//! (curriculum levels and distillations; the specialists' steps are counted, their rollouts on
//! their clusters are not drawn), and every generalist's train-split evaluation.

use std::path::{Path, PathBuf};

use super::manifest::{Manifest, StageResult};
use super::stage_env::stages_dir;
use crate::plot::{plot_panels, Series};
use crate::tasks::split_name;
use crate::train::RunDir;
use crate::{Result, TrainError};
use unidex_sim::objects::Split;

/// One run's curves; x is the run's env steps so far, y a success rate in percent.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PipelineCurve {
    /// Each level's and each distillation's episode-end success, in stage order.
    pub rollouts: Vec<(f64, f64)>,
    /// Each generalist's train-split success (mean action, fresh drop poses), `SG_1` first.
    pub generalists: Vec<(f64, f64)>,
}

/// Reads the curves of the pipeline run in `root` from its manifest and its stages' metrics.
pub fn pipeline_curve(root: &Path) -> Result<PipelineCurve> {
    let manifest = Manifest::load(root)?.ok_or_else(|| TrainError::RunDir {
        path: Manifest::path(root),
        message: "no pipeline manifest: not a pipeline run, or not started".into(),
    })?;
    let mut curve = PipelineCurve::default();
    let mut offset = 0.0f64;
    for stage in &manifest.stages {
        let steps = match &stage.result {
            StageResult::Ppo(r) => r.env_steps,
            StageResult::Distill(r) => r.env_steps,
            StageResult::Eval { splits } => {
                let train = split_name(Split::Train);
                if let Some(s) = splits.iter().find(|s| s.split == train) {
                    curve.generalists.push((offset, 100.0 * s.success_rate));
                }
                continue;
            }
            _ => continue,
        };
        if !stage.name.contains("-specialist-") {
            let metrics = RunDir::new(&stages_dir(root).join(&stage.name)).read_metrics()?;
            for m in &metrics {
                if let (Some(x), Some(s)) = (m["env_steps"].as_f64(), m["success_rate"].as_f64()) {
                    curve.rollouts.push((offset + x, 100.0 * s));
                }
            }
        }
        offset += steps as f64;
    }
    Ok(curve)
}

/// Mean of each point with up to `window − 1` points before it (same x).
fn smooth(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    (0..points.len())
        .map(|i| {
            let w = &points[i.saturating_sub(window.max(1) - 1)..=i];
            (
                points[i].0,
                w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64,
            )
        })
        .collect()
}

/// Draws the curves of the named runs into a PNG at `path`: the stages' rollout success (smoothed
/// over 4 logged episode ends) above, the generalists' train-split evaluations below.
pub fn plot_pipeline_curves(path: &Path, runs: &[(String, PathBuf)]) -> Result<()> {
    let mut rollouts = Vec::new();
    let mut generalists = Vec::new();
    for (name, root) in runs {
        let c = pipeline_curve(root)?;
        rollouts.push(Series {
            name: name.clone(),
            points: smooth(&c.rollouts, 4),
        });
        generalists.push(Series {
            name: name.clone(),
            points: c.generalists,
        });
    }
    plot_panels(
        path,
        "env steps of the run",
        &[
            (
                "Training success of the levels' and distillations' own rollouts",
                "success (%)",
                (0.0, 100.0),
                rollouts,
            ),
            (
                "Generalists SG_i on the train split (mean action, fresh poses)",
                "success (%)",
                (0.0, 100.0),
                generalists,
            ),
        ],
    )
}
