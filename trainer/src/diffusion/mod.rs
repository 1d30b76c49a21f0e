//! Diffusion-policy distillation (UniDexFPM sec. IV-B, eqs. 9-10; Chi et al. 2023): a DDPM over
//! short action sequences, conditioned on the last observation frames, trained on a teacher's
//! successful episodes.
//!
//! - [`schedule`]: the squared-cosine noise schedule, forward noising and the reverse step.
//! - [`denoiser`]: the transformer noise predictor `ε_θ(A_k, k, O)` with causal action tokens.
//! - [`policy`]: the ε-prediction loss, seeded sampling and the EMA of the weights.
//! - [`dataset`]: demonstrations read back from MCAP logs and their `(T_o, T_p)` windows.
//! - [`export`]: the student as the runtime's int8 diffusion blob.
//! - [`runtime_student`]: the exported student run by the runtime's sampler in rollouts.
//! - [`dagger_baseline`]: the DAgger baseline (an MLP trained online with the teacher labelling).
//! - [`run`]: `unidex diffusion`, demos → student (+ BC and DAgger baselines) → evaluation.

pub mod dagger_baseline;
pub mod dataset;
pub mod denoiser;
pub mod export;
pub mod policy;
pub mod run;
pub mod runtime_student;
pub mod schedule;

pub use dagger_baseline::DaggerBaselineConfig;
pub use dataset::{read_demos, window, DemoEpisode, ObsNormalizer};
pub use denoiser::{step_embedding, Denoiser, DenoiserConfig};
pub use export::diffusion_blob;
pub use policy::{ema_decay, ema_update, DiffusionPolicy};
pub use run::{
    collect_demos, cosine_lr, train_diffusion, DemoConfig, DiffusionEval, DiffusionRunConfig,
};
pub use runtime_student::{is_diffusion_blob, DiffusionRuntimePolicy};
pub use schedule::NoiseSchedule;
