//! Tasks beside the grasp task of the crate root (which moves here in the restructuring of issue
//! 15: one module per task holding its env, observation layout, reward and success).
//!
//! - [`fpm`]: UniDexFPM's functional pre-grasp manipulation — its goal errors, success test and
//!   rewards so far.

pub mod fpm;
