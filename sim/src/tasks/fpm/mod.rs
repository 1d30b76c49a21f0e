//! UniDexFPM's functional pre-grasp manipulation task (paper sec. III; the numbers of its release
//! in `../shared/reference/unidexfpm-released.md`): bring an object lying anywhere on the table to
//! a goal pose relative to the palm, with the fingers at the goal grasp's joint angles.
//!
//! - [`at_rest`]: whether a goal's hand clears the table with the object at rest (a diagnostic).
//! - [`env`]: the arm + hand environment (DLS IK wrist action, servoed arm, 30 Hz, 300 steps).
//! - [`observation`]: the teacher observation (Table I on this 26-joint rig: 200 values).
//! - [`parts`]: the functional parts of each procedural category, where goal grasps go.
//! - [`goal_cloud`]: the hand + object point cloud of a goal grasp, for the goal clustering.
//! - [`goals`]: goal synthesis (approach, close, force-closure check, gravity hold test) and its
//!   on-disk cache.
//! - [`reward`]: the goal errors φ_p, φ_θ, φ_j (eqs. 2-4), the success test, the mutual reward
//!   (eqs. 5-8) and the PPO-Sum baseline.

pub mod at_rest;
pub mod env;
pub mod goal_cloud;
pub mod goals;
pub mod observation;
pub mod parts;
pub mod reward;

pub use at_rest::{goal_clearance_at_rest, goal_palm_at_rest, goal_reach_at_rest};
pub use env::{FingerTargets, FpmEnv, FpmEnvConfig, FpmStep};
pub use goal_cloud::{goal_cloud, GOAL_RENDER_WRIST};
pub use goals::{Goal, GoalConfig, GoalSynthesis, ObjectGoals, SynthesisStats};
pub use observation::{FPM_ACTION_DIM, FPM_OBS_DIM, RIG_JOINTS};
pub use parts::{functional_parts, FunctionalPart, Region};
pub use reward::{
    fpm_reward, goal_errors, ArmPenalty, FpmPose, FpmReward, FpmRewardConfig, FpmRewardKind,
    GoalErrors, FINGER_JOINTS,
};
