//! The GiGSL pipeline of UniDexGrasp++ (sec. 4.2–4.4, Algorithm 3 lines 1–11, and with
//! `[pipeline.vision]` lines 12–19), run by
//! `unidex train` when the config has a `[pipeline]` section.
//!
//! Every step is a *stage* with a folder of its own, `RUN_DIR/stages/NNN-label/`, that it alone
//! writes (reading only the folders of earlier stages):
//!
//! ```text
//! 001-geometry                 point-cloud autoencoder (frozen) and z of every training task
//! 002-clustering               GeoClustering into N_clu clusters (or the random / category baselines)
//! 003-curriculum               the curriculum's levels (GeoCurriculum, OCL or one level)
//! 004-level-0 … level-L        PPO per level, each from the previous level's weights → SG_1
//! eval-sg1                     SG_1 on the three splits
//! gigsl1-specialist-00 … -NN   SG_1 cloned per cluster, PPO on the cluster's tasks (parallel)
//! gigsl1-distill               DAgger + critic (eq. 1) from the specialists → SG_2
//! eval-sg2, gigsl2-…           … until the success saturates or gigsl_iterations cycles ran
//! vision-distill, eval-vg1, vgigsl1-specialist-NN, vgigsl1-distill, eval-vg2, …
//!                              with `[pipeline.vision]`: the vision student of the run's policy
//!                              and vision GiGSL (Algorithm 3 lines 12-19, vision_walk.rs)
//! ```
//!
//! A finished stage writes `result.json` into its folder and is recorded in the manifest
//! `RUN_DIR/pipeline.json` (both atomically); a resumed run skips recorded stages and continues the
//! others from their own checkpoints (the autoencoder after every epoch; PPO and DAgger stages
//! between episodes), ending bit-identical to an uninterrupted run. Each stage's seed comes from
//! the run seed and its label ([`stage_seed`]), so results depend neither on the order stages run
//! in nor on how many run at once. At the end the last generalist is copied to `RUN_DIR/checkpoints/`, so `unidex eval`,
//! `export` and `rollout` treat the run like any other, and `RUN_DIR/eval.md` shows every
//! generalist in the layout of Table 1.

mod ablation_table;
mod clustering_stage;
mod config;
mod control;
mod curriculum_stage;
mod curves;
mod distill_stage;
mod driver;
mod eval_stage;
mod fork;
mod geometry_stage;
mod gigsl;
mod level_rule;
mod manifest;
mod ppo_stage;
mod publish;
mod run;
mod slurm;
mod stage_env;
mod stage_lock;
mod stage_seed;
mod vision_config;
mod vision_stage;
mod vision_walk;

pub use ablation_table::{
    ablation_table_markdown, parse_ablation_run, run_progress, AblationRun, EvalAt, RunProgress,
};
pub use config::{ClusterChoice, CurriculumChoice, Learner, PipelineConfig};
pub use control::StopAt;
pub use curves::{pipeline_curve, plot_pipeline_curves, PipelineCurve};
pub use fork::fork_pipeline;
pub use geometry_stage::encoder_path;
pub use level_rule::LevelRule;
pub use manifest::{
    config_sha256, first_difference, DistillResult, ForkRecord, Manifest, PpoResult,
    SelectedSnapshot, StageRecord, StageResult, VisionResult, VisionStep, MANIFEST_FORMAT,
    MANIFEST_VERSION, STAGE_FORMAT,
};
pub use publish::{table1_markdown, GeneralistEval};
pub use run::{
    init_pipeline, ready_stages, run_pipeline, run_stage, PipelineOptions, PipelineSummary,
};
pub use slurm::{Executor, SlurmOptions};
pub use stage_lock::{LockHolder, LOCK_FILE};
pub use stage_seed::stage_seed;
pub use vision_config::VisionStagesConfig;

pub(crate) use clustering_stage::load_assignment;
pub(crate) use stage_env::{stages_dir, subset};
