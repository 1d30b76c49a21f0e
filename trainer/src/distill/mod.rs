//! Policy distillation: DAgger with a critic (UniDexGrasp++ eq. 1), and its collection loop in the
//! envs.

mod collect;
mod dagger;
mod scripted;

pub use collect::dagger_iteration;
pub use dagger::{distill_step, DaggerBuffer, DistillLoss};
pub use scripted::ScriptedGuide;
