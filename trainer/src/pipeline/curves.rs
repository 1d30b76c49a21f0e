//! The learning curves of pipeline runs against each run's cumulative env steps, in the layout of
//! UniDexGrasp++ Fig. 4 (one curve per variant): the training success of the stages' own rollouts
//! (curriculum levels, distillations, and for a cycle's specialists, which train side by side, the
//! mean over the specialists of each logged episode end on their own clusters, at the steps of all
//! of them together; the vision stages' after them), and every generalist's train-split
//! evaluation (state and vision).

use std::path::{Path, PathBuf};

use super::gigsl::is_specialist;
use super::manifest::{Manifest, StageResult, VisionStep};
use super::stage_env::stages_dir;
use crate::plot::{plot_panels, Series};
use crate::tasks::split_name;
use crate::train::RunDir;
use crate::{Result, TrainError};
use unidex_sim::objects::Split;

/// One run's curves; x is the run's env steps so far, y a success rate in percent.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PipelineCurve {
    /// Each level's, each specialist batch's and each distillation's episode-end success, in stage
    /// order.
    pub rollouts: Vec<(f64, f64)>,
    /// Each generalist's train-split success (mean action; fresh drop poses, or the training tasks
    /// themselves with `tasks.eval_train_tasks`), `SG_1` first.
    pub generalists: Vec<(f64, f64)>,
    /// Each vision generalist's train-split success (`[pipeline.vision]`: VG_1, VG_2, …), whose
    /// stages' rollouts follow the state ones in `rollouts`.
    pub vision: Vec<(f64, f64)>,
}

/// Reads the curves of the pipeline run in `root` from its manifest and its stages' metrics.
pub fn pipeline_curve(root: &Path) -> Result<PipelineCurve> {
    let manifest = Manifest::load(root)?.ok_or_else(|| TrainError::RunDir {
        path: Manifest::path(root),
        message: "no pipeline manifest: not a pipeline run, or not started".into(),
    })?;
    let mut curve = PipelineCurve::default();
    let mut offset = 0.0f64;
    // The specialists of the current cycle (their episode ends and total steps), drawn as one.
    let mut batch = SpecialistBatch::default();
    for stage in &manifest.stages {
        let steps = match &stage.result {
            StageResult::Ppo(r) => r.env_steps,
            StageResult::Distill(r) => r.env_steps,
            StageResult::Eval { splits } => {
                batch.flush(&mut curve, &mut offset);
                if let Some(s) = train_row(splits) {
                    curve.generalists.push((offset, s));
                }
                continue;
            }
            StageResult::Vision(r) if r.step == VisionStep::Eval => {
                batch.flush(&mut curve, &mut offset);
                if let Some(s) = train_row(&r.splits) {
                    curve.vision.push((offset, s));
                }
                continue;
            }
            StageResult::Vision(r) => r.env_steps,
            _ => continue,
        };
        let metrics = RunDir::new(&stages_dir(root).join(&stage.name)).read_metrics()?;
        // Episode ends: (env steps within the stage, success %).
        let ends = crate::plot::success_points(&metrics);
        if is_specialist(&stage.name) {
            batch.ends.push(ends);
            batch.steps += steps as f64;
            continue;
        }
        batch.flush(&mut curve, &mut offset);
        curve
            .rollouts
            .extend(ends.iter().map(|&(x, y)| (offset + x, y)));
        offset += steps as f64;
    }
    batch.flush(&mut curve, &mut offset);
    Ok(curve)
}

/// The train-split success of an evaluation's rows, in percent.
fn train_row(splits: &[crate::train::SplitResult]) -> Option<f64> {
    let train = split_name(Split::Train);
    splits
        .iter()
        .find(|s| s.split == train)
        .map(|s| 100.0 * s.success_rate)
}

/// The specialists of one GiGSL cycle, which train side by side.
#[derive(Default)]
struct SpecialistBatch {
    /// Each specialist's episode ends: (env steps within its stage, success %).
    ends: Vec<Vec<(f64, f64)>>,
    /// Their env steps together.
    steps: f64,
}

impl SpecialistBatch {
    /// Appends the batch to `curve` after `offset` — the k-th episode end at the k-th ends' steps
    /// of all specialists together, with their mean success — and moves `offset` past it.
    fn flush(&mut self, curve: &mut PipelineCurve, offset: &mut f64) {
        let rounds = self.ends.iter().map(Vec::len).min().unwrap_or(0);
        for r in 0..rounds {
            let x: f64 = self.ends.iter().map(|m| m[r].0).sum();
            let y = self.ends.iter().map(|m| m[r].1).sum::<f64>() / self.ends.len() as f64;
            curve.rollouts.push((*offset + x, y));
        }
        *offset += self.steps;
        *self = SpecialistBatch::default();
    }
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
            markers: false,
        });
        generalists.push(Series {
            name: name.clone(),
            points: c.generalists,
            markers: true,
        });
        if !c.vision.is_empty() {
            generalists.push(Series {
                name: format!("{name}: vision VG_i"),
                points: c.vision,
                markers: true,
            });
        }
    }
    plot_panels(
        path,
        "env steps of the run",
        &[
            (
                "Training success of each stage's own rollouts (specialists: their mean)",
                "success (%)",
                (0.0, 100.0),
                rollouts,
            ),
            (
                "Generalists SG_i (and vision VG_i) on the train split (mean action, the run's evaluation)",
                "success (%)",
                (0.0, 100.0),
                generalists,
            ),
        ],
    )
}
