//! Training runs: the config file, the run folder, and the PPO training loop.

mod config;
mod geometry_stage;
mod ppo_run;
pub mod run_dir;
pub mod runner_file;
pub mod selection;
mod teacher;
mod warm_start;

pub use config::{LoopConfig, TrainConfig};
pub use geometry_stage::{
    encoder_file, encoder_path, geometry_encoder, load_encoder, load_encoder_file, one_task_z,
    sample_clouds, task_features, GeometryConfig,
};
pub use ppo_run::{
    category_rows, eval_markdown, evaluate_splits, fresh_model, load_hand, log_iteration, par_for,
    ppo_iteration, save_ppo_checkpoint, train_ppo, train_state, with_threads, CategoryResult,
    IterationMetrics, PpoClock, Progress, Quiet, SplitResult, TrainSummary,
};
pub use run_dir::{RunDir, TrainState};
pub use teacher::Teacher;
pub use warm_start::{
    save_warm_checkpoint, warm_start_round, warm_start_step, RoundReport, WarmStart,
    WarmStartConfig, WarmTeacher, WARM_DATA_FILE,
};
