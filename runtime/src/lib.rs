//! unidex-runtime: run an exported int8 grasping policy inside a hard real-time 1 kHz loop.
//!
//! `no_std`, no `alloc`: every buffer is sized by const generics or borrowed from the caller.
//! A [`Controller`] validates each observation, runs the policy every k-th tick with integer-only
//! int8 kernels ([`Kernel`]), interpolates targets between policy steps, and passes every
//! command through the [`SafetyLimits`] layer. Policies come as a [`PolicyBlob`] written by
//! [`blob::write_blob`] (format: `docs/policy-format.md`).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]
// Numeric kernels index several arrays with one counter; iterator chains would obscure them.
#![allow(clippy::needless_range_loop)]

#[cfg(feature = "arm")]
pub mod arm;
#[cfg(feature = "arm")]
pub mod arm_safety;
pub mod blob;
#[cfg(feature = "capi")]
pub mod capi;
mod clock;
mod command;
mod controller;
mod crc32;
pub mod diffusion;
mod fault;
mod fixed_point;
mod inference;
pub mod kernel;
mod observation;
mod projection;
pub mod reference;
mod safety;
mod safety_limits;
mod softmath;

pub use blob::{Activation, BlobError, BlobSpec, LayerSpec, PolicyBlob, Section};
pub use clock::{Clock, Instant, MockClock};
pub use command::{Command, Mode};
pub use controller::{Controller, ControllerConfig, LoadError};
pub use crc32::crc32;
pub use fault::{Fault, LimitFlags};
pub use fixed_point::{round_saturate, Requant};
pub use inference::{dequantise_action, InferenceError, InferenceScratch};
pub use kernel::{CpuFeatures, Epilogue, Kernel, VerifiedKernel};
pub use observation::Observation;
pub use projection::{project, Ball, PairHalfspace, ProjectionProblem, ProjectionReport};
pub use safety::{SafetyState, COUPLED_TOLERANCE};
pub use safety_limits::{Coupling, LimitsError, SafetyLimits, Workspace, MAX_COUPLINGS};

/// The types most hosts need.
pub mod prelude {
    pub use crate::{
        Clock, Command, Controller, ControllerConfig, Fault, Instant, Kernel, Mode, Observation,
        PolicyBlob, SafetyLimits,
    };
}
