//! UniDexFPM's functional pre-grasp manipulation task (paper sec. III; the numbers of its release
//! in `../shared/reference/unidexfpm-released.md`): bring an object lying anywhere on the table to
//! a goal pose relative to the palm, with the fingers at the goal grasp's joint angles.
//!
//! - [`parts`]: the functional parts of each procedural category, where goal grasps go.
//! - [`goals`]: goal synthesis (approach, close, force-closure check, gravity hold test) and its
//!   on-disk cache.
//! - [`reward`]: the goal errors φ_p, φ_θ, φ_j (eqs. 2-4), the success test, the mutual reward
//!   (eqs. 5-8) and the PPO-Sum baseline.

pub mod goals;
pub mod parts;
pub mod reward;

pub use goals::{Goal, GoalConfig, GoalSynthesis, ObjectGoals, SynthesisStats};
pub use parts::{functional_parts, FunctionalPart, Region};
pub use reward::{
    fpm_reward, goal_errors, ArmPenalty, FpmPose, FpmReward, FpmRewardConfig, FpmRewardKind,
    GoalErrors, FINGER_JOINTS,
};
