//! UniDexFPM's teachers (issue 15): PPO experts on the arm + hand environment of
//! `unidex_sim::tasks::fpm`, trained with the grasping trainer's PPO core.
//!
//! - [`expert`]: the batched FPM rollout, one PPO iteration, and the mean-action evaluation.
//! - [`goal_clusters`]: `unidex goal-clusters` — the goals' hand + object clouds, the autoencoder,
//!   K-Means into the experts' clusters.
//! - [`curriculum`]: the expert's tolerance and goal curricula (not in the paper).
//! - [`moe`]: `unidex fpm-moe` — the mixture (each goal routed to its cluster's expert) against a
//!   single expert on the same goals.
//! - [`run`]: `unidex fpm` — one expert on a set of synthesised goals, its metrics and evaluation.

pub mod curriculum;
pub mod expert;
pub mod goal_clusters;
pub mod moe;
pub mod run;

pub use curriculum::{
    CurriculumState, CurriculumStep, GoalCurriculum, GoalOrder, SuccessWindow, ToleranceCurriculum,
};
pub use expert::{fpm_iteration, FpmEval, FpmIteration, FpmRunner, FpmRunnerState, FpmTask};
pub use goal_clusters::{
    cluster_goals, load_goals, write_goal_clusters, GoalAssignment, GoalClusterConfig, GoalClusters,
};
pub use moe::{run_moe, FpmExpert, MoeConfig, MoeRow, MoeSplit};
pub use run::{load_tasks, load_tasks_of_split, run_fpm, ClusterSet, FpmConfig, FINAL_EVAL_SEED};
