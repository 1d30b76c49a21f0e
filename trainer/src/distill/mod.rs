//! Policy distillation: DAgger with a critic (UniDexGrasp++ eq. 1).

mod dagger;

pub use dagger::{distill_step, DaggerBuffer, DistillLoss};
