//! The hand instantiated in one rapier world, with its actuation and sensing.
//!
//! # Structure (the core engineering choice of the simulator)
//! The palm is a free dynamic rigid body driven by the 6 root actuators as a force
//! and a torque (UniDexGrasp++ B.1: "a_z is the scaled force applied to the hand
//! root"); the hand has no gravity (as in the Isaac Gym reference setup), and the
//! palm has linear and angular damping so a constant command gives a bounded speed.
//! Each finger is a *small multibody of its own*: the joint that attaches a finger
//! to the palm is an impulse joint, every joint further along the finger is a
//! reduced-coordinate multibody joint. Rapier refactors a dense mass matrix per
//! multibody per substep, O(n³) in its DOFs: five chains of 8-11 DOFs instead of one
//! 24-DOF tree is what makes the hand fast, while the multibody chains keep the
//! phalanges from drifting apart under grasp loads. [`HandStructure`] keeps the
//! other two layouts for the benchmark that justified the choice.

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;

use super::model::{HandModel, HandShape};

/// How the hand's joints are mapped onto rapier joints.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandStructure {
    /// One multibody per finger; finger-to-palm joints are impulse joints (default).
    #[default]
    FingerMultibodies,
    /// The whole hand is one 24-DOF multibody with a free palm root.
    SingleMultibody,
    /// Every joint is an impulse joint (needs more PGS iterations to hold a grasp).
    ImpulseJoints,
}

/// Collision group of hand colliders (hand parts never collide with each other).
pub const GROUP_HAND: Group = Group::GROUP_1;
/// Collision group of the manipulated object.
pub const GROUP_OBJECT: Group = Group::GROUP_2;
/// Collision group of the table.
pub const GROUP_TABLE: Group = Group::GROUP_3;

/// Gains and limits of the hand actuators.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    /// Finger PD stiffness (N m / rad). Default 3.0.
    pub finger_stiffness: f32,
    /// Finger PD damping (N m s / rad). Default 0.1.
    pub finger_damping: f32,
    /// Root force at |a| = 1 (N). Default 12.
    pub root_max_force: f32,
    /// Root torque at |a| = 1 (N m). Default 0.6.
    pub root_max_torque: f32,
    /// Palm linear damping (1/s). Default 8.
    pub root_linear_damping: f32,
    /// Palm angular damping (1/s). Default 8.
    pub root_angular_damping: f32,
    /// Friction coefficient of the hand's skin. Default 1.0.
    pub hand_friction: f32,
    /// What the six root actions command ([`RootControl`]). Default `"wrench"`.
    #[serde(skip_serializing_if = "RootControl::is_wrench")]
    pub root_control: RootControl,
    /// With `root_control = "target"`: speed of the wrist target at |a| = 1 (m/s). Default 0.5.
    #[serde(skip_serializing_if = "is_default_target_speed")]
    pub root_target_speed: f32,
    /// With `root_control = "target"`: turn rate of the wrist target at |a| = 1 (rad/s).
    /// Default 1.5.
    #[serde(skip_serializing_if = "is_default_target_rate")]
    pub root_target_rate: f32,
    /// With `root_control = "target"`: position gain from the target's lead to the root force
    /// (N/m), clipped at `root_max_force`. Default 300.
    #[serde(skip_serializing_if = "is_default_kp")]
    pub root_kp: f32,
    /// With `root_control = "target"`: rotation gain from the target's lead (rotation vector,
    /// rad) to the root torque (N m/rad), clipped at `root_max_torque`. Default 0.5.
    #[serde(skip_serializing_if = "is_default_kp_rot")]
    pub root_kp_rot: f32,
}

/// How the root actions `a[0..6]` drive the palm.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RootControl {
    /// A world-frame force `a[0..3]·root_max_force` and torque `a[3..6]·root_max_torque` (with
    /// heavy `root_*_damping` a velocity-like command, as in the released code).
    #[default]
    Wrench,
    /// A wrist pose target that the actions move (`a[0..3]·root_target_speed` m/s,
    /// `a[3..6]·root_target_rate` rad/s, world frame; zero keeps it), tracked by a P controller
    /// on every physics step (`root_kp`, `root_kp_rot`, clipped at the max force and torque) with
    /// the palm's damping as the D term; the target leads the palm by at most 5 cm and 0.3 rad
    /// (anti-windup against contacts). Zero action holds the pose, so a grasp is held without
    /// bang-bang commands. Not in the papers or the released code.
    Target,
}

impl RootControl {
    fn is_wrench(&self) -> bool {
        *self == RootControl::Wrench
    }
}

fn is_default_target_speed(v: &f32) -> bool {
    *v == 0.5
}
fn is_default_target_rate(v: &f32) -> bool {
    *v == 1.5
}
fn is_default_kp(v: &f32) -> bool {
    *v == 300.0
}
fn is_default_kp_rot(v: &f32) -> bool {
    *v == 0.5
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        ActuatorConfig {
            finger_stiffness: 3.0,
            finger_damping: 0.1,
            root_max_force: 12.0,
            root_max_torque: 0.6,
            root_linear_damping: 8.0,
            root_angular_damping: 8.0,
            hand_friction: 1.0,
            root_control: RootControl::Wrench,
            root_target_speed: 0.5,
            root_target_rate: 1.5,
            root_kp: 300.0,
            root_kp_rot: 0.5,
        }
    }
}

/// A rapier joint handle of either kind.
#[derive(Clone, Copy, Debug)]
enum JointHandle {
    Impulse(ImpulseJointHandle),
    Multibody(MultibodyJointHandle),
}

/// The hand inside one physics world.
#[derive(Clone, Debug)]
pub struct HandRig {
    /// Rigid body handle of each model body (index 0: palm).
    pub bodies: Vec<RigidBodyHandle>,
    /// Colliders of each model body.
    pub colliders: Vec<Vec<ColliderHandle>>,
    joints: Vec<JointHandle>,
    /// The structure used to build the rig.
    pub structure: HandStructure,
    /// Actuator configuration.
    pub actuators: ActuatorConfig,
}

fn collider_for(shape: &HandShape) -> ColliderBuilder {
    match *shape {
        HandShape::CapsuleZ {
            half_height,
            radius,
        } => ColliderBuilder::capsule_z(half_height, radius),
        HandShape::Cuboid { half_extents } => {
            ColliderBuilder::cuboid(half_extents.x, half_extents.y, half_extents.z)
        }
        HandShape::Ball { radius } => ColliderBuilder::ball(radius),
        // rapier cylinders are along y; URDF cylinders along z.
        HandShape::CylinderZ {
            half_height,
            radius,
        } => ColliderBuilder::cylinder(half_height, radius).position(Pose::from_rotation(
            Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2),
        )),
    }
}

fn joint_data(model: &HandModel, j: usize, target: f32, act: &ActuatorConfig) -> GenericJoint {
    let joint = &model.joints[j];
    let frame = GenericJoint::complete_ang_frame(joint.axis);
    GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
        .local_frame1(joint.origin * Pose::from_rotation(frame))
        .local_frame2(Pose::from_rotation(frame))
        .limits(JointAxis::AngX, [joint.lower, joint.upper])
        .motor_model(JointAxis::AngX, MotorModel::ForceBased)
        .motor_position(
            JointAxis::AngX,
            target,
            act.finger_stiffness,
            act.finger_damping,
        )
        .motor_max_force(JointAxis::AngX, joint.effort)
        .build()
}

impl HandRig {
    /// Inserts the hand into `world` with the palm at `palm_pose` and every joint at
    /// `q` (rad, clamped to its limits), at rest.
    pub fn build(
        world: &mut PhysicsWorld,
        model: &HandModel,
        palm_pose: Pose,
        q: &[f32],
        structure: HandStructure,
        actuators: ActuatorConfig,
    ) -> Self {
        let q: Vec<f32> = model
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| q.get(i).copied().unwrap_or(0.0).clamp(j.lower, j.upper))
            .collect();
        // Body poses by forward kinematics (parents precede children in `bodies`).
        let mut world_pose = vec![palm_pose; model.bodies.len()];
        for (b, body) in model.bodies.iter().enumerate().skip(1) {
            let j = &model.joints[body.parent_joint.expect("non-root body has a parent joint")];
            let rot = Pose::from_rotation(Rotation::from_axis_angle(
                j.axis,
                q[body.parent_joint.unwrap()],
            ));
            world_pose[b] = world_pose[j.parent] * j.origin * rot;
        }
        let groups = InteractionGroups::new(
            GROUP_HAND,
            GROUP_OBJECT | GROUP_TABLE,
            InteractionTestMode::And,
        );
        let mut bodies = Vec::with_capacity(model.bodies.len());
        let mut colliders = Vec::with_capacity(model.bodies.len());
        for (b, body) in model.bodies.iter().enumerate() {
            let mut rb = RigidBodyBuilder::dynamic()
                .pose(world_pose[b])
                .gravity_scale(0.0)
                .can_sleep(false)
                .additional_mass_properties(body.mass);
            if b == 0 {
                rb = rb
                    .linear_damping(actuators.root_linear_damping)
                    .angular_damping(actuators.root_angular_damping);
            }
            let h = world.insert_body(rb);
            let mut cs = Vec::new();
            for (pose, shape) in &body.shapes {
                let base = collider_for(shape);
                let local = *pose * base.position;
                let c = base
                    .position(local)
                    .density(0.0)
                    .friction(actuators.hand_friction)
                    .collision_groups(groups);
                cs.push(world.insert_collider(c, Some(h)));
            }
            bodies.push(h);
            colliders.push(cs);
        }
        let mut joints = Vec::with_capacity(model.joints.len());
        for (i, j) in model.joints.iter().enumerate() {
            let data = joint_data(model, i, q[i], &actuators);
            let (p, c) = (bodies[j.parent], bodies[j.child]);
            let use_multibody = match structure {
                HandStructure::SingleMultibody => true,
                HandStructure::ImpulseJoints => false,
                HandStructure::FingerMultibodies => j.parent != 0,
            };
            let handle = if use_multibody {
                JointHandle::Multibody(
                    world
                        .multibody_joints
                        .insert(p, c, data, true)
                        .expect("hand joints form a tree, so a multibody joint always inserts"),
                )
            } else {
                JointHandle::Impulse(world.insert_impulse_joint(p, c, data))
            };
            joints.push(handle);
        }
        HandRig {
            bodies,
            colliders,
            joints,
            structure,
            actuators,
        }
    }

    /// Sets the PD position target (rad) of finger joint `j`.
    pub fn set_joint_target(&self, world: &mut PhysicsWorld, j: usize, target: f32) {
        let (k, d) = (
            self.actuators.finger_stiffness,
            self.actuators.finger_damping,
        );
        match self.joints[j] {
            JointHandle::Impulse(h) => {
                if let Some(joint) = world.impulse_joints.get_mut(h, false) {
                    joint.data.set_motor_position(JointAxis::AngX, target, k, d);
                }
            }
            JointHandle::Multibody(h) => {
                if let Some((mb, link)) = world.multibody_joints.get_mut(h) {
                    if let Some(l) = mb.link_mut(link) {
                        l.joint
                            .data
                            .set_motor_position(JointAxis::AngX, target, k, d);
                    }
                }
            }
        }
    }

    /// Joint angle (rad) of joint `j`, from the poses of its two bodies.
    pub fn joint_angle(&self, world: &PhysicsWorld, model: &HandModel, j: usize) -> f32 {
        let joint = &model.joints[j];
        let p = world.bodies[self.bodies[joint.parent]].position();
        let c = world.bodies[self.bodies[joint.child]].position();
        // Relative rotation of the child w.r.t. the joint frame on the parent.
        let rel = (p.rotation * joint.origin.rotation).inverse() * c.rotation;
        let s = rel.xyz().dot(joint.axis);
        2.0 * s.atan2(rel.w)
    }

    /// Joint velocity (rad/s) of joint `j`.
    pub fn joint_velocity(&self, world: &PhysicsWorld, model: &HandModel, j: usize) -> f32 {
        let joint = &model.joints[j];
        let pb = &world.bodies[self.bodies[joint.parent]];
        let cb = &world.bodies[self.bodies[joint.child]];
        let axis_world = pb.position().rotation * joint.origin.rotation * joint.axis;
        (cb.angvel() - pb.angvel()).dot(axis_world)
    }

    /// Applies the root wrench for this physics step: force (N) and torque (N m) in
    /// the world frame. Forces are cleared first, so call it once before each step.
    pub fn apply_root_wrench(&self, world: &mut PhysicsWorld, force: Vector, torque: Vector) {
        let rb = &mut world.bodies[self.bodies[0]];
        rb.reset_forces(true);
        rb.reset_torques(true);
        rb.add_force(force, true);
        rb.add_torque(torque, true);
    }
}
