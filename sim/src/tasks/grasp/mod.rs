//! UniDexGrasp++'s tabletop grasping task (sec. 3, appendix B): the env, its observation layout,
//! its rewards (the released terms and the paper's eqs. 6-9) and the privileged scripted grasp.
//! The crate root re-exports these modules under their old paths (`unidex_sim::env`, …).
//!
//! - [`env`]: [`GraspEnv`](env::GraspEnv), one episode of one task in one rapier world.
//! - [`observation`]: the 300-value state observation and its documented layout.
//! - [`reward`]: the reward terms and the success test.
//! - [`scripted`]: the privileged top-down scripted grasp.

pub mod env;
pub mod observation;
pub mod reward;
pub mod scripted;
