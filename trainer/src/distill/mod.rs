//! Policy distillation: DAgger with a critic (UniDexGrasp++ eq. 1), and its collection loop in the
//! envs, and the buffer's checkpoint file.

mod buffer_file;
mod collect;
mod dagger;
mod labels;
mod scripted;

pub use buffer_file::{DAGGER_BUFFER_FORMAT, DAGGER_BUFFER_VERSION};
pub use collect::dagger_iteration;
pub use dagger::{distill_epochs, distill_step, DaggerBuffer, DistillLoss};
pub use labels::DistillLabels;
pub use scripted::ScriptedGuide;
