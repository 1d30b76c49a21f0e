//! A trained state policy as the teacher of a student: its config, its policy and, when it is
//! geometry-aware (its observation holds the task's z, sec. 3.2), the frozen encoder that makes
//! z for any task the student is trained or evaluated on.

use std::sync::Arc;

use faer::Par;
use unidex_sim::hand::HandModel;

use super::{load_encoder, task_features, RunDir, TrainConfig};
use crate::geometry::PointCloudAe;
use crate::ppo::ActorCritic;
use crate::tasks::TaskSet;
use crate::Result;

/// A teacher run loaded by [`RunDir::load_teacher`].
pub struct Teacher {
    /// The teacher run's config.
    pub cfg: TrainConfig,
    /// Its policy (newest complete checkpoint, normaliser included).
    pub ac: ActorCritic,
    /// Its frozen point-cloud encoder when the run is geometry-aware.
    pub encoder: Option<PointCloudAe>,
}

impl Teacher {
    /// `set` with every task's geometry feature `z = E(P_{t=0})` attached when the teacher is
    /// geometry-aware (so the runner writes z into its observation, as in the teacher's own
    /// training and evaluation); unchanged otherwise.
    pub fn with_features(
        &mut self,
        mut set: TaskSet,
        model: Arc<HandModel>,
        par: Par,
    ) -> Result<TaskSet> {
        if let Some(ae) = self.encoder.as_mut() {
            set.features = Some(task_features(ae, &self.cfg, model, &set, par)?);
        }
        Ok(set)
    }
}

impl RunDir {
    /// The run as a teacher: config, policy and, for a geometry-aware run, its frozen encoder
    /// (a pipeline keeps it in its geometry stage).
    pub fn load_teacher(&self) -> Result<Teacher> {
        let (cfg, ac, _) = self.load_policy()?;
        let encoder = load_encoder(&cfg, self)?;
        Ok(Teacher { cfg, ac, encoder })
    }
}
