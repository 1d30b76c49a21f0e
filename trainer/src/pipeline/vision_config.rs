//! `[pipeline.vision]`: the vision student of the pipeline's own state generalist, as stages of
//! the same run (UniDexGrasp++ Algorithm 3 lines 12-19, appendix B.2): VG_1 by cross-modal DAgger
//! from the run's policy, then vision GiGSL cycles — a specialist per GeoCluster fine-tuned by PPO
//! with the backbone frozen, VG_{i+1} distilled from them — each a stage with its own seed, so
//! `unidex stage` and `--executor slurm` run them like the state stages.

use serde::{Deserialize, Serialize};
use unidex_sim::vision::VisionConfig;

use crate::vision::{VisionDaggerConfig, VisionGigslConfig, VisionRunConfig, VisionStudentConfig};
use crate::Result;

/// The vision stages' settings; every field as in a `unidex vision` config (docs/training/vision.md),
/// whose teacher here is the pipeline's final state generalist and whose seeds are the stages'.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionStagesConfig {
    /// Envs stepped per DAgger update. Default 64.
    pub num_envs: usize,
    /// DAgger updates of VG_1's distillation. Default 2,000.
    pub updates: usize,
    /// Updates between a distillation's checkpoints (a killed stage resumes from the newest).
    /// Default 100.
    pub checkpoint_every: usize,
    /// The student's shapes.
    pub student: VisionStudentConfig,
    /// The cross-modal DAgger with eq. 1's critic term (`beta` must be 0 with GiGSL cycles).
    pub dagger: VisionDaggerConfig,
    /// The renderer of P_t.
    pub render: VisionConfig,
    /// Vision GiGSL: `cycles` (default 0: VG_1 only), `specialist` (each specialist's PPO with
    /// the backbone frozen), `distill_updates` (each VG_{i+1}'s DAgger updates) and `saturation`
    /// (a cycle gaining less on the training split ends them).
    pub gigsl: VisionGigslConfig,
}

impl Default for VisionStagesConfig {
    fn default() -> Self {
        let run = VisionRunConfig::default();
        VisionStagesConfig {
            num_envs: run.num_envs,
            updates: run.updates,
            checkpoint_every: run.checkpoint_every,
            student: run.student,
            dagger: run.dagger,
            render: run.render,
            gigsl: run.gigsl,
        }
    }
}

impl VisionStagesConfig {
    /// The settings as the config of one vision stage (written into its checkpoints' metadata):
    /// `seed` (the stage's), `threads`, no teacher field (the teacher is the run's own policy, and
    /// the metadata must not depend on where the run folder is), no fine-tuning of its own, no
    /// noisy evaluation.
    pub fn run_config(&self, seed: u64, threads: usize) -> VisionRunConfig {
        VisionRunConfig {
            seed,
            threads,
            num_envs: self.num_envs,
            updates: self.updates,
            checkpoint_every: self.checkpoint_every,
            student: self.student.clone(),
            dagger: self.dagger.clone(),
            render: self.render.clone(),
            gigsl: self.gigsl.clone(),
            ..VisionRunConfig::default()
        }
    }

    /// Checks every count and range; errors name `source` and the field (`pipeline.vision.…`).
    pub fn validate(&self, source: &str) -> Result<()> {
        self.run_config(0, 1).check(source, "pipeline.vision.")
    }
}
