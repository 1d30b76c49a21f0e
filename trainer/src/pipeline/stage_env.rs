//! What a stage is given: the run's shared inputs, its own folder and seed, the stop signal and its
//! progress; and what it hands back.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use unidex_sim::hand::HandModel;

use super::control::{Control, StageProgress};
use super::StageResult;
use crate::tasks::TaskSet;
use crate::train::TrainConfig;

/// The inputs every stage may read: the run's config, the hand and the training tasks.
#[derive(Clone)]
pub(crate) struct Shared {
    /// The run's config (with its `[pipeline]`).
    pub cfg: TrainConfig,
    /// The run folder.
    pub root: PathBuf,
    /// The hand of every env.
    pub model: Arc<HandModel>,
    /// The training tasks (geometry features attached once the geometry stage is done).
    pub train: TaskSet,
    /// The run's `config.toml`, for error messages.
    pub source: String,
}

/// `RUN_DIR/stages/`.
pub(crate) fn stages_dir(root: &Path) -> PathBuf {
    root.join("stages")
}

/// One stage's place in the run.
pub(crate) struct StageEnv<'a, 'p> {
    /// Folder name, `NNN-label`.
    pub name: String,
    /// The label (the name without its number), which also derives the seed.
    pub label: String,
    /// `RUN_DIR/stages/<name>/`, created; the stage reads and writes only here (and reads the
    /// folders of the stages it depends on).
    pub dir: PathBuf,
    /// The seed of the stage's random streams ([`super::stage_seed`]).
    pub seed: u64,
    /// The run's shared inputs.
    pub shared: &'a Shared,
    /// The stop signal.
    pub control: &'a Control,
    /// Where progress goes.
    pub progress: StageProgress<'a, 'p>,
}

impl<'a> StageEnv<'a, '_> {
    /// The run's config.
    pub fn cfg(&self) -> &'a TrainConfig {
        &self.shared.cfg
    }

    /// The `[pipeline]` section.
    pub fn pipeline(&self) -> &'a super::PipelineConfig {
        self.shared.cfg.pipeline.as_ref().expect("a pipeline run")
    }

    /// True when the stage must stop after `iteration` iterations (see [`super::StopAt`]).
    pub fn should_stop(&self, iteration: usize) -> bool {
        self.control.should_stop(&self.label, iteration)
    }

    /// The stage's own training config, written as its `config.toml` and into its checkpoints:
    /// the run's, with the stage's seed, `iterations` as `train.iterations`, no `[pipeline]`, and
    /// `warm_start.rounds` = 0 (a DAgger-learner stage sets its own rounds).
    pub fn stage_config(&self, iterations: usize) -> TrainConfig {
        let mut c = self.shared.cfg.clone();
        c.seed = self.seed;
        c.train.iterations = iterations;
        c.train.evaluate = false;
        c.pipeline = None;
        c.warm_start.rounds = 0;
        c
    }
}

/// How a stage's run ended.
pub(crate) enum Ran {
    /// Finished, with its result.
    Done(StageResult),
    /// Stopped by the stop signal; its folder holds what a resumed run continues from.
    Stopped,
}

/// The tasks `ids` of `train` (objects shared), with their geometry features.
pub(crate) fn subset(train: &TaskSet, ids: &[usize]) -> TaskSet {
    let dim = unidex_sim::observation::GEOMETRY_DIM;
    TaskSet {
        objects: train.objects.clone(),
        tasks: ids.iter().map(|&i| train.tasks[i]).collect(),
        features: train.features.as_ref().map(|z| {
            ids.iter()
                .flat_map(|&i| z[i * dim..(i + 1) * dim].iter().copied())
                .collect()
        }),
    }
}
