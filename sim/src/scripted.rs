//! A scripted top-down grasp (approach, descend, close, lift) that uses the
//! privileged object state. It is the built-in demo policy and a physics check:
//! if it cannot lift boxes, cylinders and spheres, the hand or contacts are wrong.

use rapier3d::math::{Rotation, Vector};

use crate::env::{finger_action, GraspEnv};
use crate::observation::{layout, ACTION_DIM, OBS_DIM};
use crate::world::palm_down_pose;

/// Gains and timing of the scripted grasp (control steps at 60 Hz).
#[derive(Clone, Copy, Debug)]
pub struct ScriptedGrasp {
    /// Wrist x offset from the object centre (m); the palm centre is 4.8 cm ahead of the wrist.
    pub wrist_offset_x: f32,
    /// Clearance of the palm above the object top during the approach (m).
    pub approach_clearance: f32,
    /// How far the palm underside presses below the object top at the grasp (m).
    pub press_depth: f32,
    /// Steps of the approach phase.
    pub approach_steps: usize,
    /// Steps of the descent phase.
    pub descend_steps: usize,
    /// Steps of the closing phase.
    pub close_steps: usize,
    /// Root position gain (N/m) and damping (N s/m).
    pub kp: f32,
    /// Root damping (N s/m).
    pub kd: f32,
    grasp_offset: Option<Vector>,
    object_top: f32,
}

impl Default for ScriptedGrasp {
    fn default() -> Self {
        ScriptedGrasp {
            wrist_offset_x: -0.09,
            approach_clearance: 0.03,
            press_depth: 0.004,
            approach_steps: 45,
            descend_steps: 30,
            close_steps: 35,
            kp: 200.0,
            kd: 20.0,
            grasp_offset: None,
            object_top: 0.0,
        }
    }
}

/// Palm half thickness of the unidex hand (m): the palm underside is this far below the wrist.
const PALM_HALF_THICKNESS: f32 = 0.011;

impl ScriptedGrasp {
    /// Starts a new episode: reads the object's top height from the world.
    pub fn reset(&mut self, env: &GraspEnv) {
        let w = env.world().expect("reset the env first");
        let mut top = f32::MIN;
        for &c in &w.object_colliders {
            top = top.max(w.physics.colliders[c].compute_aabb().maxs.z);
        }
        self.object_top = top;
        self.grasp_offset = None;
    }

    /// The action for the current observation at control step `t`.
    pub fn act(&mut self, env: &GraspEnv, obs: &[f32; OBS_DIM], t: usize) -> [f32; ACTION_DIM] {
        let v3 = |r: std::ops::Range<usize>| {
            Vector::new(obs[r.start], obs[r.start + 1], obs[r.start + 2])
        };
        let obj = v3(layout::OBJ_POS);
        let wrist = v3(layout::ROOT_POS);
        let above = self.object_top + PALM_HALF_THICKNESS;
        let (t_app, t_desc, t_close) = (
            self.approach_steps,
            self.approach_steps + self.descend_steps,
            self.approach_steps + self.descend_steps + self.close_steps,
        );
        let grasp_z = above - self.press_depth;
        let target = if t < t_app {
            Vector::new(
                obj.x + self.wrist_offset_x,
                obj.y,
                above + self.approach_clearance,
            )
        } else if t < t_desc {
            let s = (t - t_app) as f32 / self.descend_steps as f32;
            Vector::new(
                obj.x + self.wrist_offset_x,
                obj.y,
                above + self.approach_clearance * (1.0 - s) + grasp_z * 0.0 - self.press_depth * s,
            )
        } else if t < t_close {
            Vector::new(wrist.x, wrist.y, grasp_z)
        } else {
            let off = *self.grasp_offset.get_or_insert(wrist - obj);
            env.target() + off
        };
        // Root wrench from a PD law on the wrist pose, normalised to the actuator limits.
        let act = env.config().physics.actuators;
        let linvel = {
            let w = env.world().expect("reset first");
            w.physics.bodies[w.hand.bodies[0]].linvel()
        };
        let f = (self.kp * (target - wrist) - self.kd * linvel) / act.root_max_force;
        let rot = Rotation::from_mat3(&rapier3d::math::Matrix::from_cols(
            Vector::new(
                obs[layout::ROOT_ROT.start],
                obs[layout::ROOT_ROT.start + 3],
                obs[layout::ROOT_ROT.start + 6],
            ),
            Vector::new(
                obs[layout::ROOT_ROT.start + 1],
                obs[layout::ROOT_ROT.start + 4],
                obs[layout::ROOT_ROT.start + 7],
            ),
            Vector::new(
                obs[layout::ROOT_ROT.start + 2],
                obs[layout::ROOT_ROT.start + 5],
                obs[layout::ROOT_ROT.start + 8],
            ),
        ));
        let err = (rot * palm_down_pose(Vector::ZERO).rotation.inverse()).to_scaled_axis();
        let angvel = {
            let w = env.world().expect("reset first");
            w.physics.bodies[w.hand.bodies[0]].angvel()
        };
        let tq = (-1.0 * err - 0.05 * angvel) / act.root_max_torque;
        let mut a = [0.0f32; ACTION_DIM];
        for (i, v) in [f.x, f.y, f.z, tq.x, tq.y, tq.z].into_iter().enumerate() {
            a[i] = v.clamp(-1.0, 1.0);
        }
        let close = if t < t_desc {
            0.0
        } else {
            ((t - t_desc) as f32 / (0.6 * self.close_steps as f32)).min(1.0)
        };
        for (j, joint) in env.model().joints.iter().enumerate() {
            let frac = match joint.name.as_str() {
                "THJ5" => 0.0,
                "THJ4" => 0.9 * close,
                "THJ2" => 0.5,
                "THJ3" | "THJ1" => 0.5,
                "LFJ5" => 0.0,
                n if n.ends_with("J4") => 0.5,
                n if n.ends_with("J3") => 0.15 + 0.85 * close,
                n if n.ends_with("J2") => 0.8 * close,
                _ => 0.0,
            };
            let q = joint.lower + frac * (joint.upper - joint.lower);
            a[6 + j] = finger_action(q, joint.lower, joint.upper);
        }
        a
    }
}
