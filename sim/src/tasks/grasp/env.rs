//! One grasping environment: reset to a task, step with a 24-d action, observe.

use std::collections::BTreeMap;
use std::sync::Arc;

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;
use sha2::{Digest, Sha256};

use crate::config::EnvConfig;
use crate::error::{Result, SimError};
use crate::hand::{ActuatorConfig, HandModel, RootControl};
use crate::observation::{layout, ACTION_DIM, GEOMETRY_DIM, NUM_FINGER_JOINTS, OBS_DIM};
use crate::reward::{grasp_reward, RewardInput, RewardTerms};
use crate::task::{Task, TaskObject};
use crate::world::{drop_onto_table, palm_down_pose, GraspWorld};

/// The result of one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct StepResult {
    /// Reward, by component (eqs. 6-9).
    pub reward: RewardTerms,
    /// The episode ended (length reached).
    pub done: bool,
    /// The object is within λ_0 of the lift target now (the success of sec. 5.1 when read at
    /// the last step).
    pub success: bool,
    /// The object has been within λ_0 of the lift target at some step of this episode (the
    /// released code's sticky success).
    pub succeeded: bool,
}

/// One environment: its own rapier world, hand and object.
pub struct GraspEnv {
    cfg: EnvConfig,
    model: Arc<HandModel>,
    world: Option<GraspWorld>,
    task: Option<Task>,
    target: Vector,
    step: usize,
    succeeded: bool,
    last_action: [f32; ACTION_DIM],
    root_wrench: [f32; 6],
    /// The wrist pose target of `root_control = "target"` (set to the palm's pose at reset).
    root_target: Pose,
    geometry: [f32; GEOMETRY_DIM],
    settled: BTreeMap<([u8; 32], [u32; 4]), Pose>,
}

/// Scales an action in (-1, 1) to a finger joint PD target (rad) (B.1).
pub fn finger_target(a: f32, lower: f32, upper: f32) -> f32 {
    lower + 0.5 * (a.clamp(-1.0, 1.0) + 1.0) * (upper - lower)
}

/// Largest lead of the wrist target over the palm (m) under `root_control = "target"`.
pub const ROOT_TARGET_MAX_LEAD: f32 = 0.05;
/// Largest rotational lead (rad).
pub const ROOT_TARGET_MAX_TURN: f32 = 0.3;

/// Moves the wrist target of `root_control = "target"` by one control step of `dt` s: translation
/// `a[0..3]·root_target_speed·dt`, rotation `a[3..6]·root_target_rate·dt` (world frame), then
/// pulls it back to within [`ROOT_TARGET_MAX_LEAD`] / [`ROOT_TARGET_MAX_TURN`] of the palm.
pub fn move_root_target(
    target: Pose,
    palm: Pose,
    a: &[f32],
    dt: f32,
    act: &ActuatorConfig,
) -> Pose {
    let v = Vector::new(a[0], a[1], a[2]) * (act.root_target_speed * dt);
    let w = Vector::new(a[3], a[4], a[5]) * (act.root_target_rate * dt);
    let mut p = target.translation + v;
    let lead = p - palm.translation;
    if lead.length() > ROOT_TARGET_MAX_LEAD {
        p = palm.translation + lead * (ROOT_TARGET_MAX_LEAD / lead.length());
    }
    let mut q = (Rotation::from_scaled_axis(w) * target.rotation).normalize();
    let turn = rotation_vector(q * palm.rotation.inverse());
    if turn.length() > ROOT_TARGET_MAX_TURN {
        q = (Rotation::from_scaled_axis(turn * (ROOT_TARGET_MAX_TURN / turn.length()))
            * palm.rotation)
            .normalize();
    }
    Pose::from_parts(p, q)
}

/// The rotation vector (axis × angle, angle in [0, π]) of `q`, whichever of ±q it is given.
fn rotation_vector(q: Rotation) -> Vector {
    if q.w < 0.0 {
        (-q).to_scaled_axis()
    } else {
        q.to_scaled_axis()
    }
}

/// The root force and torque that pull the palm toward `target` (P control, clipped to the
/// actuator limits; the palm's damping is the D term).
pub fn track_root_target(target: Pose, palm: Pose, act: &ActuatorConfig) -> (Vector, Vector) {
    let clip = |v: Vector, max: f32| {
        let n = v.length();
        if n > max {
            v * (max / n)
        } else {
            v
        }
    };
    let force = clip(
        (target.translation - palm.translation) * act.root_kp,
        act.root_max_force,
    );
    let torque = clip(
        rotation_vector(target.rotation * palm.rotation.inverse()) * act.root_kp_rot,
        act.root_max_torque,
    );
    (force, torque)
}

/// Inverse of [`finger_target`].
pub fn finger_action(q: f32, lower: f32, upper: f32) -> f32 {
    (2.0 * (q - lower) / (upper - lower) - 1.0).clamp(-1.0, 1.0)
}

impl GraspEnv {
    /// A new environment (no task loaded until [`GraspEnv::reset`]).
    pub fn new(cfg: EnvConfig, model: Arc<HandModel>) -> Self {
        GraspEnv {
            cfg,
            model,
            world: None,
            task: None,
            target: Vector::ZERO,
            step: 0,
            succeeded: false,
            last_action: [0.0; ACTION_DIM],
            root_wrench: [0.0; 6],
            root_target: Pose::IDENTITY,
            geometry: [0.0; GEOMETRY_DIM],
            settled: BTreeMap::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The hand model.
    pub fn model(&self) -> &HandModel {
        &self.model
    }

    /// Drops the object with the task's rotation onto the table, lets it settle,
    /// and returns its settled pose moved over the table centre (sec. 3). Cached
    /// per (object, rotation): the result is a pure function of the task.
    fn settle(&mut self, task: &Task, object: &TaskObject) -> Pose {
        let key = (object.content_hash, task.rotation.map(f32::to_bits));
        if let Some(p) = self.settled.get(&key) {
            return *p;
        }
        let p = drop_onto_table(
            object,
            task.rotation(),
            [0.0, 0.0],
            self.cfg.drop_height,
            &self.cfg.physics,
            self.cfg.settle_steps,
        );
        let pose = Pose::from_parts(Vector::new(0.0, 0.0, p.translation.z), p.rotation);
        self.settled.insert(key, pose);
        pose
    }

    /// Starts an episode on `task` with `object`; returns the first observation.
    pub fn reset(&mut self, task: Task, object: &TaskObject) -> [f32; OBS_DIM] {
        let pose = self.settle(&task, object);
        let [x, y, z] = self.cfg.hand_start;
        let [dx, dy, dz, rx, ry, rz] = task.start_offset;
        let nominal = palm_down_pose(Vector::new(x + dx, y + dy, z + dz));
        let palm = if [rx, ry, rz] == [0.0; 3] {
            nominal
        } else {
            Pose::from_parts(
                nominal.translation,
                Rotation::from_scaled_axis(Vector::new(rx, ry, rz)) * nominal.rotation,
            )
        };
        let q0: Vec<f32> = self
            .model
            .joints
            .iter()
            .map(|j| 0.0f32.clamp(j.lower, j.upper))
            .collect();
        let world = GraspWorld::new(
            &self.cfg.physics,
            &self.model,
            palm,
            &q0,
            vec![object_collider(object)],
            pose,
        );
        self.target = Vector::new(0.0, 0.0, pose.translation.z + self.cfg.lift_height);
        self.world = Some(world);
        self.task = Some(task);
        self.step = 0;
        self.succeeded = false;
        self.root_wrench = [0.0; 6];
        self.root_target = palm;
        self.last_action = [0.0; ACTION_DIM];
        for (j, joint) in self.model.joints.iter().enumerate() {
            self.last_action[6 + j] = finger_action(q0[j], joint.lower, joint.upper);
        }
        self.geometry = [0.0; GEOMETRY_DIM];
        self.observe()
    }

    /// Sets the 64-d geometry feature z written into every observation.
    pub fn set_geometry_feature(&mut self, z: &[f32; GEOMETRY_DIM]) {
        self.geometry = *z;
    }

    /// The current task.
    pub fn task(&self) -> Option<Task> {
        self.task
    }

    /// Control steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// The action of the last step, clipped to [-1, 1] (after a reset: zero root wrench and the
    /// finger actions that hold the initial joint positions).
    pub fn last_action(&self) -> [f32; ACTION_DIM] {
        self.last_action
    }

    /// Sets the lift height (m above the object's settled position) of the episodes that later
    /// resets start; the running episode keeps its target. Call it between episodes only: the
    /// object's rise is measured from `target − lift_height`.
    pub fn set_lift_height(&mut self, h: f32) {
        self.cfg.lift_height = h;
    }

    /// The lift height of this env's episodes (m above the settled object).
    pub fn lift_height(&self) -> f32 {
        self.cfg.lift_height
    }

    /// The lift target (m).
    pub fn target(&self) -> Vector {
        self.target
    }

    /// The physics world (after [`GraspEnv::reset`]).
    pub fn world(&self) -> Option<&GraspWorld> {
        self.world.as_ref()
    }

    /// Applies a 24-d action for one control step (1/control_hz s). Entries are
    /// clipped to [-1, 1]: 0..3 root force (× root_max_force N, world frame),
    /// 3..6 root torque (× root_max_torque N m), 6..24 finger PD targets scaled to
    /// the joint limits. A wrong length or a non-finite entry is an error.
    pub fn step(&mut self, action: &[f32]) -> Result<(StepResult, [f32; OBS_DIM])> {
        crate::error::check_action(action, ACTION_DIM)?;
        let world = self.world.as_mut().ok_or_else(|| SimError::InvalidInput {
            what: "step".into(),
            message: "reset the environment before stepping".into(),
        })?;
        let mut a = [0.0f32; ACTION_DIM];
        for (o, v) in a.iter_mut().zip(action) {
            *o = v.clamp(-1.0, 1.0);
        }
        let act = self.cfg.physics.actuators;
        let mut force = Vector::new(a[0], a[1], a[2]) * act.root_max_force;
        let mut torque = Vector::new(a[3], a[4], a[5]) * act.root_max_torque;
        let target_control = act.root_control == RootControl::Target;
        if target_control {
            let dt = 1.0 / self.cfg.control_hz;
            let palm = *world.physics.bodies[world.hand.bodies[0]].position();
            self.root_target = move_root_target(self.root_target, palm, &a, dt, &act);
        }
        for (j, joint) in self.model.joints.iter().enumerate() {
            world.hand.set_joint_target(
                &mut world.physics,
                j,
                finger_target(a[6 + j], joint.lower, joint.upper),
            );
        }
        for _ in 0..self.cfg.substeps() {
            if target_control {
                let palm = *world.physics.bodies[world.hand.bodies[0]].position();
                (force, torque) = track_root_target(self.root_target, palm, &act);
            }
            world
                .hand
                .apply_root_wrench(&mut world.physics, force, torque);
            world.step();
        }
        self.root_wrench = [force.x, force.y, force.z, torque.x, torque.y, torque.z];
        let prev_action = std::mem::replace(&mut self.last_action, a);
        self.step += 1;
        let obs = self.observe();
        // The fingertip positions were just written into the observation.
        let t = layout::TIP_POS.start;
        let tips: [Vector; 5] = std::array::from_fn(|k| {
            Vector::new(obs[t + 3 * k], obs[t + 3 * k + 1], obs[t + 3 * k + 2])
        });
        let w = world_ref(&self.world);
        let obj = w.object_pose().translation;
        let palm = *w.physics.bodies[w.hand.bodies[0]].position();
        let rise = obj.z - (self.target.z - self.cfg.lift_height);
        let input = RewardInput {
            fingertips: &tips,
            palm,
            obj,
            target: self.target,
            a_z: a[2],
            rise,
            fingers: a[6..].iter().sum::<f32>() / NUM_FINGER_JOINTS as f32,
        };
        let reward = grasp_reward(&self.cfg.reward, &input).with_action_rate(
            self.cfg.reward.w_action_rate,
            &a,
            &prev_action,
        );
        let success = (obj - self.target).length() < self.cfg.reward.lambda_0;
        self.succeeded |= success;
        Ok((
            StepResult {
                reward,
                done: self.step >= self.cfg.episode_length,
                success,
                succeeded: self.succeeded,
            },
            obs,
        ))
    }

    /// The wrist pose target of `root_control = "target"` (the palm's start pose after reset;
    /// unused with the wrench root).
    pub fn root_target(&self) -> Pose {
        self.root_target
    }

    /// World positions of the five fingertips (m).
    pub fn fingertip_positions(&self) -> [Vector; 5] {
        let w = world_ref(&self.world);
        let mut out = [Vector::ZERO; 5];
        for (o, tp) in out.iter_mut().zip(self.model.fingertips.iter()) {
            *o = w.physics.bodies[w.hand.bodies[tp.body]].position() * tp.local;
        }
        out
    }

    /// Builds the observation of the current state (layout in [`crate::observation`]).
    pub fn observe(&self) -> [f32; OBS_DIM] {
        let w = world_ref(&self.world);
        let m = &self.model;
        let mut o = [0.0f32; OBS_DIM];
        let act = self.cfg.physics.actuators;
        for j in 0..NUM_FINGER_JOINTS.min(m.joints.len()) {
            let q = w.hand.joint_angle(&w.physics, m, j);
            let qd = w.hand.joint_velocity(&w.physics, m, j);
            o[layout::JOINT_POS.start + j] = q;
            o[layout::JOINT_VEL.start + j] = qd;
            let jt = &m.joints[j];
            let target = finger_target(self.last_action[6 + j], jt.lower, jt.upper);
            let tau = act.finger_stiffness * (target - q) - act.finger_damping * qd;
            o[layout::DOF_FORCE.start + 6 + j] = tau.clamp(-jt.effort, jt.effort);
        }
        o[layout::DOF_FORCE.start..layout::DOF_FORCE.start + 6].copy_from_slice(&self.root_wrench);
        let dt = w.physics.integration_parameters.dt;
        for (k, tp) in m.fingertips.iter().enumerate() {
            let rb = &w.physics.bodies[w.hand.bodies[tp.body]];
            let p = rb.position() * tp.local;
            let r = rb.position().rotation;
            put3(&mut o, layout::TIP_POS.start + 3 * k, p);
            o[layout::TIP_ROT.start + 4 * k..layout::TIP_ROT.start + 4 * k + 4]
                .copy_from_slice(&[r.x, r.y, r.z, r.w]);
            put3(
                &mut o,
                layout::TIP_LINVEL.start + 3 * k,
                rb.velocity_at_point(p),
            );
            put3(&mut o, layout::TIP_ANGVEL.start + 3 * k, rb.angvel());
            let (f, t) = contact_wrench(w, &w.hand.colliders[tp.body], p, dt);
            put3(&mut o, layout::TIP_FORCE.start + 3 * k, f);
            put3(&mut o, layout::TIP_TORQUE.start + 3 * k, t);
        }
        let palm = w.physics.bodies[w.hand.bodies[0]].position();
        put3(&mut o, layout::ROOT_POS.start, palm.translation);
        put_rot(&mut o, layout::ROOT_ROT.start, palm.rotation);
        o[layout::LAST_ACTION].copy_from_slice(&self.last_action);
        let ob = &w.physics.bodies[w.object];
        put3(&mut o, layout::OBJ_POS.start, ob.translation());
        put_rot(&mut o, layout::OBJ_ROT.start, ob.position().rotation);
        put3(&mut o, layout::OBJ_LINVEL.start, ob.linvel());
        put3(&mut o, layout::OBJ_ANGVEL.start, ob.angvel());
        o[layout::GEOMETRY].copy_from_slice(&self.geometry);
        o
    }

    /// sha256 of the full dynamic state: every body's pose and velocity (bit
    /// patterns, in arena order) and the step counter. Equal hashes ⇔ equal states.
    pub fn state_hash(&self) -> [u8; 32] {
        let w = world_ref(&self.world);
        let mut h = Sha256::new();
        h.update((self.step as u64).to_le_bytes());
        if self.cfg.physics.actuators.root_control == RootControl::Target {
            let t = self.root_target;
            for x in [
                t.translation.x,
                t.translation.y,
                t.translation.z,
                t.rotation.x,
                t.rotation.y,
                t.rotation.z,
                t.rotation.w,
            ] {
                h.update(x.to_bits().to_le_bytes());
            }
        }
        w.hash_bodies(&mut h);
        h.finalize().into()
    }
}

fn world_ref(w: &Option<GraspWorld>) -> &GraspWorld {
    w.as_ref().expect("environment used before reset")
}

fn put3(o: &mut [f32], at: usize, v: Vector) {
    o[at..at + 3].copy_from_slice(&[v.x, v.y, v.z]);
}

fn put_rot(o: &mut [f32], at: usize, r: rapier3d::math::Rotation) {
    let m = rapier3d::math::Matrix::from_quat(r);
    // Row-major.
    for row in 0..3 {
        for col in 0..3 {
            o[at + 3 * row + col] = m.col(col)[row];
        }
    }
}

/// Net contact force (N) and torque about `about` (N m) on a set of colliders,
/// from the contact impulses of the last physics step.
fn contact_wrench(
    w: &GraspWorld,
    colliders: &[ColliderHandle],
    about: Vector,
    dt: f32,
) -> (Vector, Vector) {
    let (mut f, mut t) = (Vector::ZERO, Vector::ZERO);
    for &c in colliders {
        for pair in w.physics.narrow_phase.contact_pairs_with(c) {
            let sign = if pair.collider1 == c { -1.0 } else { 1.0 };
            let c1 = &w.physics.colliders[pair.collider1];
            for m in pair.manifolds() {
                for pt in &m.points {
                    let force = sign * pt.data.impulse / dt * m.data.normal;
                    let at: Vector = *c1.position() * pt.local_p1;
                    f += force;
                    t += (at - about).cross(force);
                }
            }
        }
    }
    (f, t)
}

/// The object's collider (material from the object, shape in the object frame).
pub fn object_collider(object: &TaskObject) -> ColliderBuilder {
    ColliderBuilder::new(object.shape.clone())
        .mass(object.mass)
        .friction(object.friction)
}
