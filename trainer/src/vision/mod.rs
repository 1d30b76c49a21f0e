//! The vision student of UniDexGrasp++ (sec. 3.4, appendix B.2): a policy on the robot state R_t
//! and the segmented scene point cloud P_t only.
//!
//! - [`input`]: the student's input type ([`VisionInput`]: R_t and P_t, no field for anything
//!   privileged) and its packing into fixed-size point sets per segment ([`VisionBatch`]).
//! - [`backbone`]: three PointNets (hand points, object points, whole cloud) and a robot-state MLP
//!   make four tokens; Transformer blocks, attention pooling and an MLP give the visual feature.
//! - [`student`]: the policy MLP on `[feature, R̂_t]` ([`VisionActor`]).
//! - [`critic`]: the critic head on the student's `[feature, R̂_t]` ([`VisionCritic`]).
//! - [`dagger`]: cross-modal DAgger from a state teacher with eq. 1's value term ([`VisionDagger`]).
//! - [`finetune`]: PPO on the policy MLP and the critic head with the backbone frozen (B.2).
//! - [`gigsl`]: vision GiGSL, specialists per GeoCluster and their distillation ([`vision_gigsl`]).
//! - [`checkpoint`], [`buffer_file`]: a run's checkpoint (student, Adam, buffer, envs, RNG), so a
//!   killed run resumes bit-identically.
//! - [`evaluate`]: the students beside their state teacher on the teacher's splits (Table 1's
//!   layout, vision beside state).
//! - [`policy`]: the student acting in one env ([`VisionStudentPolicy`], `unidex rollout`).
//! - [`saved`]: a run folder's students read back (`unidex eval`, `unidex rollout`).
//! - [`run`]: `unidex vision`, a distillation run from a trained state policy and its evaluation.

pub mod backbone;
pub mod buffer_file;
pub mod checkpoint;
pub mod critic;
pub mod dagger;
pub(crate) mod distill_loop;
pub mod evaluate;
pub mod finetune;
pub mod gigsl;
pub mod input;
pub mod policy;
pub mod run;
pub mod saved;
pub mod student;

pub use backbone::{BackboneConfig, VisionBackbone};
pub use critic::VisionCritic;
pub use dagger::{
    vision_distill_step, PendingStep, VisionDagger, VisionDaggerConfig, VisionDaggerStats,
    VisionTeacher,
};
pub use evaluate::{student_actions, NamedRows, NoisyEval, VisionEval};
pub use finetune::{finetune_vision, VisionFinetuneConfig};
pub use gigsl::{teacher_assignment, vision_gigsl, VisionGeneralist, VisionGigslConfig};
pub use input::{PointSetConfig, VisionBatch, VisionInput, POINT_CHANNELS, ROBOT_DIM};
pub use policy::VisionStudentPolicy;
pub use run::{train_vision, VisionRunConfig};
pub use saved::{
    best_student, evaluate_vision_run, load_students, vision_run_config, SavedStudents,
};
pub use student::{VisionActor, VisionStudentConfig};
