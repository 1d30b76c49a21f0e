//! One module per task, each holding its env, observation layout, reward and success (issue 15);
//! the robot models, objects, world building, vision, record/replay and `VecEnv` at the crate root
//! serve them.
//!
//! - [`grasp`]: UniDexGrasp++'s tabletop grasping (re-exported at the crate root as before).
//! - [`fpm`]: UniDexFPM's functional pre-grasp manipulation — its goal errors, success test and
//!   rewards so far.

pub mod fpm;
pub mod grasp;
