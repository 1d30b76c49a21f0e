//! UniDexFPM's teachers (issue 15): PPO experts on the arm + hand environment of
//! `unidex_sim::tasks::fpm`, trained with the grasping trainer's PPO core.
//!
//! - [`expert`]: the batched FPM rollout, one PPO iteration, and the mean-action evaluation.
//! - [`run`]: `unidex fpm` — one expert on a set of synthesised goals, its metrics and evaluation.

pub mod expert;
pub mod run;

pub use expert::{fpm_iteration, FpmIteration, FpmRunner, FpmRunnerState, FpmTask};
pub use run::{load_tasks, run_fpm, FpmConfig};
