//! The vision student as a [`Policy`] of one env (`unidex rollout --policy VISION_RUN`): every
//! control step it renders P_t from the env's current state with the run's camera config (noise
//! seeded by the step, as in training) and acts with its clipped mean action on R_t and P_t.

use faer::Par;
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::rollout::Policy;
use unidex_sim::vision::{VisionConfig, VisionScratch};
use unidex_sim::GraspEnv;

use super::input::VisionInput;
use super::student::VisionActor;

/// A vision student acting in one env.
pub struct VisionStudentPolicy {
    /// The student.
    pub student: VisionActor,
    /// The renderer of its clouds (the run's `[render]`).
    pub render: VisionConfig,
    /// A name for logs (e.g. `VG_2`).
    pub label: String,
    scratch: VisionScratch,
}

impl VisionStudentPolicy {
    /// `student` seeing clouds rendered with `render`.
    pub fn new(student: VisionActor, render: VisionConfig, label: &str) -> Self {
        VisionStudentPolicy {
            student,
            render,
            label: label.into(),
            scratch: VisionScratch::default(),
        }
    }
}

impl Policy for VisionStudentPolicy {
    fn reset(&mut self, _env: &GraspEnv) {}

    fn act(&mut self, env: &GraspEnv, obs: &[f32; OBS_DIM], _t: usize) -> [f32; ACTION_DIM] {
        let cloud = env.point_cloud(&self.render, &mut self.scratch);
        let input = VisionInput::from_observation(obs, cloud);
        let mut a = [0.0; ACTION_DIM];
        a.copy_from_slice(&self.student.mean_action(&[input], Par::Seq));
        a
    }

    fn name(&self) -> String {
        format!("vision student {}", self.label)
    }
}
