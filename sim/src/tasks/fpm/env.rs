//! One UniDexFPM environment: a UR10e-class arm carrying the hand over the table, an object lying
//! anywhere on it, and a goal grasp ([`super::goals`]) to bring the object and fingers to.
//!
//! # The rig
//! The arm ([`ArmModel`], `assets/arms/ur10e.urdf`) stands beside the table at
//! [`FpmEnvConfig::arm_base`]; its flange carries two wrist joints (Shadow WRJ2 about the palm's y
//! axis, then WRJ1 about its x axis, with the Shadow hand's limits) and then the palm of the
//! project's hand, fingers along the flange's z axis. The arm and wrist joints are position
//! servos that track their targets at their velocity limits (the URDF's, [`WRIST_SPEED`]): the
//! arm is treated as an ideal high-gain servo (the release's PD 4,000/80 on a 30 kg arm), so the
//! palm is a kinematic body moved along the arm's forward kinematics every physics step, pushing
//! whatever it touches. The arm's links do not collide (they stay well above the table in this
//! task); the hand's 18 finger joints keep the grasping rig's PD actuators and per-finger
//! multibodies.
//!
//! # Action (26-D in [−1, 1], UniDexFPM sec. III-B and its release)
//! `a[0..3]`: flange translation `Δp = a·wrist_speed·dt` (world frame); `a[3..6]`: flange rotation
//! by the Euler-XYZ angles `a·wrist_turn_rate·dt`; both turned into arm joint-target deltas by one
//! damped least-squares step (λ = [`FpmEnvConfig::ik_lambda`]) from the current targets and
//! saturated to the joint limits (the convention of the runtime's `pose_delta_targets`). `a[6..8]`: wrist
//! and `a[8..26]`: finger joint-target deltas `a·hand_rate·dt`, saturated to the limits; with
//! [`FpmEnvConfig::finger_targets`] `= "absolute"` the finger channels are the grasp task's
//! absolute targets instead (`a = −1 … 1` spans each joint's range, [`finger_target`]).
//!
//! # Episode
//! 30 Hz control, 300 steps; the object gets a uniformly random orientation with probability 0.8
//! (else its library pose) and a uniform position in [`FpmEnvConfig::object_region`], is dropped
//! from 1 cm and settles; the episode ends on success (φ_p ≤ 1 cm, φ_θ ≤ 0.1 rad, φ_j ≤ 0.2 rad),
//! when the object leaves the table, or at the last step. Reward: [`fpm_reward`] (mutual or
//! PPO-Sum).

use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::tasks::grasp::env::finger_target;

use super::observation::{layout, ARM_JOINTS, FPM_ACTION_DIM, FPM_OBS_DIM, OBS_CLIP, WRIST_JOINTS};
use super::reward::{fpm_reward, FpmPose, FpmReward, FpmRewardConfig, FINGER_JOINTS};
use crate::arm::ArmModel;
use crate::env::object_collider;
use crate::error::{Result, SimError};
use crate::hand::HandModel;
use crate::task::TaskObject;
use crate::world::{
    drop_onto_table, palm_down_pose, GraspWorld, PhysicsConfig, TABLE_HALF_EXTENTS,
};

/// Limits of the wrist joints (rad): Shadow WRJ2 (radial/ulnar deviation, about palm y) and WRJ1
/// (flexion, about palm x).
pub const WRIST_LIMITS: [[f32; 2]; WRIST_JOINTS] = [[-0.524, 0.175], [-0.698, 0.489]];
/// Speed limit of the wrist servos (rad/s).
pub const WRIST_SPEED: f32 = 2.0;

/// How the 18 finger channels `a[8..26]` set the finger joint targets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FingerTargets {
    /// Target deltas `a·hand_rate·dt` added to the previous targets, saturated to the limits: the
    /// paper's and the release's (default).
    #[default]
    Delta,
    /// Absolute targets, `a = −1 … 1` spanning each joint's range: the grasp task's mapping
    /// (UniDexGrasp++ B.1, [`finger_target`]). Not in UniDexFPM: exploration noise on an absolute
    /// target does not accumulate from step to step as it does on a delta, and holding a target
    /// inside the range is a constant action instead of a zero-mean one.
    Absolute,
}

/// Settings of the FPM environment (every field has a default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FpmEnvConfig {
    /// Hand URDF (a relative path is resolved against `assets/`, as [`crate::config::asset_path`] does).
    pub hand_urdf: PathBuf,
    /// Arm URDF.
    pub arm_urdf: PathBuf,
    /// Control rate (Hz). Default 30 (the release).
    pub control_hz: f32,
    /// Control steps per episode. Default 300.
    pub episode_length: usize,
    /// Physics of the world (rate, solver, finger actuators); default 120 Hz, 4 steps per control step.
    pub physics: PhysicsConfig,
    /// Arm base position (m, world frame; the base is not rotated). Default (−0.8, 0, 0): beside
    /// the table's −x edge, at the table top's height.
    pub arm_base: [f32; 3],
    /// Palm position at the start of every episode (m): palm down, fingers along +x. Default
    /// (0, 0, 0.3).
    pub home_palm: [f32; 3],
    /// Distance from the flange to the wrist joints and the palm (m). Default 0.03.
    pub mount_offset: f32,
    /// Flange speed at |a| = 1 (m/s). Default 1.0 (3.3 cm per step at 30 Hz).
    pub wrist_speed: f32,
    /// Flange turn rate at |a| = 1 (rad/s per Euler angle). Default π.
    pub wrist_turn_rate: f32,
    /// Hand joint-target rate at |a| = 1 (rad/s). Default 20 (0.67 rad per step at 30 Hz).
    pub hand_rate: f32,
    /// How the finger channels set their targets. Default delta (the release). The wrist joints
    /// always take deltas at `hand_rate`.
    #[serde(skip_serializing_if = "is_delta")]
    pub finger_targets: FingerTargets,
    /// DLS damping λ. Default 0.05.
    pub ik_lambda: f64,
    /// Probability of a uniformly random object orientation at reset. Default 0.8.
    pub random_orientation: f32,
    /// Half extents (m) of the table region the object is placed in, around the table centre.
    /// Default (0.2, 0.2).
    pub object_region: [f32; 2],
    /// Drop height of the object's lowest point (m). Default 0.01.
    pub drop_height: f32,
    /// Most physics steps the dropped object gets to come to rest. Default 240.
    pub settle_steps: usize,
    /// The reward.
    pub reward: FpmRewardConfig,
}

impl Default for FpmEnvConfig {
    fn default() -> Self {
        FpmEnvConfig {
            hand_urdf: "hands/unidex_hand.urdf".into(),
            arm_urdf: "arms/ur10e.urdf".into(),
            control_hz: 30.0,
            episode_length: 300,
            physics: PhysicsConfig::default(),
            arm_base: [-0.8, 0.0, 0.0],
            home_palm: [0.0, 0.0, 0.3],
            mount_offset: 0.03,
            wrist_speed: 1.0,
            wrist_turn_rate: std::f32::consts::PI,
            hand_rate: 20.0,
            finger_targets: FingerTargets::Delta,
            ik_lambda: 0.05,
            random_orientation: 0.8,
            object_region: [0.2, 0.2],
            drop_height: 0.01,
            settle_steps: 240,
            reward: FpmRewardConfig::default(),
        }
    }
}

fn is_delta(f: &FingerTargets) -> bool {
    *f == FingerTargets::Delta
}

fn bad(field: &str, message: String) -> SimError {
    SimError::Config {
        source_name: "FPM env".into(),
        field: field.into(),
        message,
    }
}

impl FpmEnvConfig {
    /// Physics steps per control step (at least 1).
    pub fn substeps(&self) -> usize {
        ((self.physics.physics_hz / self.control_hz).round() as usize).max(1)
    }

    /// Checks every field; the error names the field and what was expected.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("control_hz", self.control_hz),
            ("physics.physics_hz", self.physics.physics_hz),
            ("wrist_speed", self.wrist_speed),
            ("wrist_turn_rate", self.wrist_turn_rate),
            ("hand_rate", self.hand_rate),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("{v}: expected a finite value > 0")));
            }
        }
        if self.physics.actuators.root_control != crate::hand::RootControl::Wrench {
            return Err(bad(
                "physics.actuators.root_control",
                "\"target\": the arm drives the hand's root here; expected \"wrench\" (the default)"
                    .into(),
            ));
        }
        if self.episode_length == 0 {
            return Err(bad("episode_length", "expected at least 1 step".into()));
        }
        if !(self.ik_lambda.is_finite() && self.ik_lambda > 0.0) {
            return Err(bad(
                "ik_lambda",
                format!("{}: expected > 0", self.ik_lambda),
            ));
        }
        if !(0.0..=1.0).contains(&self.random_orientation) {
            return Err(bad(
                "random_orientation",
                format!(
                    "{}: expected a probability in [0, 1]",
                    self.random_orientation
                ),
            ));
        }
        let [hx, hy] = self.object_region;
        if !(0.0..TABLE_HALF_EXTENTS[0]).contains(&hx)
            || !(0.0..TABLE_HALF_EXTENTS[1]).contains(&hy)
        {
            return Err(bad(
                "object_region",
                format!(
                    "{:?}: expected half extents in [0, 0.6) m",
                    self.object_region
                ),
            ));
        }
        for (field, v) in [("arm_base", self.arm_base), ("home_palm", self.home_palm)] {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(bad(field, format!("{v:?}: expected finite numbers")));
            }
        }
        if !(self.mount_offset.is_finite()
            && self.drop_height.is_finite()
            && self.drop_height >= 0.0)
        {
            return Err(bad(
                "mount_offset",
                "mount_offset and drop_height must be finite (drop_height >= 0)".into(),
            ));
        }
        Ok(())
    }
}

/// The result of one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FpmStep {
    /// The reward and its components.
    pub reward: FpmReward,
    /// The episode ended (success, the object left the table, or the last step).
    pub done: bool,
    /// The success test held at this step.
    pub success: bool,
    /// The object left the table.
    pub off_table: bool,
}

fn iso(p: &Pose) -> Isometry3<f64> {
    let (t, r) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
        UnitQuaternion::from_quaternion(Quaternion::new(
            f64::from(r.w),
            f64::from(r.x),
            f64::from(r.y),
            f64::from(r.z),
        )),
    )
}

fn pose(i: &Isometry3<f64>) -> Pose {
    let (t, q) = (i.translation.vector, i.rotation.quaternion());
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// One FPM environment: its own rapier world with table, hand and object, and the arm's state.
pub struct FpmEnv {
    cfg: FpmEnvConfig,
    hand: Arc<HandModel>,
    arm: Arc<ArmModel>,
    base: Isometry3<f64>,
    home: [f64; ARM_JOINTS],
    world: Option<GraspWorld>,
    goal: FpmPose,
    bbox: [f32; 6],
    q_arm: [f64; ARM_JOINTS],
    arm_target: [f64; ARM_JOINTS],
    qd_arm: [f64; ARM_JOINTS],
    q_wrist: [f32; WRIST_JOINTS],
    wrist_target: [f32; WRIST_JOINTS],
    qd_wrist: [f32; WRIST_JOINTS],
    finger_target: [f32; FINGER_JOINTS],
    step: usize,
}

impl FpmEnv {
    /// A new environment; solves the arm's home configuration (the palm at `home_palm`, palm
    /// down) by iterated DLS and fails when it is out of reach.
    pub fn new(cfg: FpmEnvConfig, hand: Arc<HandModel>, arm: Arc<ArmModel>) -> Result<Self> {
        cfg.validate()?;
        if hand.joints.len() != FINGER_JOINTS || arm.dof() != ARM_JOINTS {
            return Err(SimError::InvalidInput {
                what: "FPM rig".into(),
                message: format!(
                    "expected a {ARM_JOINTS}-joint arm and an {FINGER_JOINTS}-joint hand, got {} and {}",
                    arm.dof(),
                    hand.joints.len()
                ),
            });
        }
        let [bx, by, bz] = cfg.arm_base.map(f64::from);
        let base = Isometry3::translation(bx, by, bz);
        let mut env = FpmEnv {
            cfg,
            hand,
            arm,
            base,
            home: [0.0; ARM_JOINTS],
            world: None,
            goal: FpmPose {
                position: [0.0; 3],
                rotation: [0.0, 0.0, 0.0, 1.0],
                joints: [0.0; FINGER_JOINTS],
            },
            bbox: [0.0; 6],
            q_arm: [0.0; ARM_JOINTS],
            arm_target: [0.0; ARM_JOINTS],
            qd_arm: [0.0; ARM_JOINTS],
            q_wrist: [0.0; WRIST_JOINTS],
            wrist_target: [0.0; WRIST_JOINTS],
            qd_wrist: [0.0; WRIST_JOINTS],
            finger_target: [0.0; FINGER_JOINTS],
            step: 0,
        };
        env.home = env.solve_home()?;
        Ok(env)
    }

    /// The flange-to-palm transform at wrist angles `w` (rad).
    fn wrist(&self, w: &[f32; WRIST_JOINTS]) -> Isometry3<f64> {
        Isometry3::translation(0.0, 0.0, f64::from(self.cfg.mount_offset))
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), f64::from(w[0]))
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), f64::from(w[1]))
    }

    /// The palm pose in the world at arm angles `q` and wrist angles `w`.
    pub fn palm_pose_at(&self, q: &[f64; ARM_JOINTS], w: &[f32; WRIST_JOINTS]) -> Pose {
        pose(&(self.base * self.arm.forward(q) * self.wrist(w)))
    }

    fn solve_home(&self) -> Result<[f64; ARM_JOINTS]> {
        let palm = iso(&palm_down_pose(Vector::from(self.cfg.home_palm)));
        let flange = self.base.inverse() * palm * self.wrist(&[0.0; WRIST_JOINTS]).inverse();
        // A UR "elbow up, tool down" seed.
        let mut q = [0.0, -1.2, 1.6, -1.97, -std::f64::consts::FRAC_PI_2, 0.0];
        let e = self.ik_toward(&mut q, &flange);
        if e.fixed_rows::<3>(0).norm() > 1e-4 || e.fixed_rows::<3>(3).norm() > 1e-3 {
            return Err(bad(
                "home_palm",
                format!(
                    "{:?}: the arm at {:?} cannot reach it palm down (left {:.4} m, {:.4} rad)",
                    self.cfg.home_palm,
                    self.cfg.arm_base,
                    e.fixed_rows::<3>(0).norm(),
                    e.fixed_rows::<3>(3).norm()
                ),
            ));
        }
        Ok(q)
    }

    /// How close the rig can bring its palm to `palm` (a world pose): damped least-squares IK of
    /// the arm (400 steps from the home angles, λ = 0.05, clamped to the joint limits, as for the
    /// home pose) for each wrist setting on a 5 × 5 grid of [`WRIST_LIMITS`], the smallest
    /// remaining flange error as (position m, rotation rad). A diagnostic of a goal set (a goal
    /// whose palm pose the arm cannot reach cannot be learned), not used by the task.
    pub fn palm_reach(&self, palm: &Pose) -> (f64, f64) {
        let palm = iso(palm);
        let mut best = (f64::INFINITY, f64::INFINITY);
        let grid = |k: usize, i: usize| {
            let [lo, hi] = WRIST_LIMITS[k];
            lo + (hi - lo) * i as f32 / 4.0
        };
        for i in 0..5 {
            for j in 0..5 {
                let w = [grid(0, i), grid(1, j)];
                let flange = self.base.inverse() * palm * self.wrist(&w).inverse();
                let mut q = self.home;
                let e = self.ik_toward(&mut q, &flange);
                let r = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
                // Position first: rotation decides between settings that reach alike.
                if r.0 + 0.1 * r.1 < best.0 + 0.1 * best.1 {
                    best = r;
                }
            }
        }
        best
    }

    /// Damped least-squares IK of the arm toward `flange` (a flange pose in the arm's base
    /// frame): at most 400 steps of λ = 0.05 from `q`, clamped to the joint limits after each,
    /// stopping once the pose error is under 1e-9; returns the error left (m, rad).
    fn ik_toward(&self, q: &mut [f64; ARM_JOINTS], flange: &Isometry3<f64>) -> Vector6<f64> {
        for _ in 0..400 {
            let e = crate::arm::pose_error(&self.arm.forward(q), flange);
            if e.norm() < 1e-9 {
                break;
            }
            let dq = self.arm.dls_step(q, &e, 0.05);
            for (qi, d) in q.iter_mut().zip(dq.iter()) {
                *qi += d;
            }
            self.clamp_arm(q);
        }
        crate::arm::pose_error(&self.arm.forward(q), flange)
    }

    fn clamp_arm(&self, q: &mut [f64; ARM_JOINTS]) {
        for (qi, j) in q.iter_mut().zip(&self.arm.joints) {
            *qi = if qi.is_finite() {
                qi.clamp(j.lower, j.upper)
            } else {
                0.5 * (j.lower + j.upper)
            };
        }
    }

    /// The configuration.
    pub fn config(&self) -> &FpmEnvConfig {
        &self.cfg
    }

    /// Replaces the reward's settings (its tolerances, weights or kind) from the next step on;
    /// the physics is untouched. The trainer's tolerance curriculum uses it.
    pub fn set_reward(&mut self, reward: FpmRewardConfig) {
        self.cfg.reward = reward;
    }

    /// The arm's home joint angles (rad).
    pub fn home(&self) -> [f64; ARM_JOINTS] {
        self.home
    }

    /// The arm's joint angles (rad).
    pub fn arm_angles(&self) -> [f64; ARM_JOINTS] {
        self.q_arm
    }

    /// The arm's joint targets (rad).
    pub fn arm_targets(&self) -> [f64; ARM_JOINTS] {
        self.arm_target
    }

    /// The wrist and finger joint targets (rad).
    pub fn hand_targets(&self) -> ([f32; WRIST_JOINTS], [f32; FINGER_JOINTS]) {
        (self.wrist_target, self.finger_target)
    }

    /// The physics world (after [`FpmEnv::reset`]).
    pub fn world(&self) -> Option<&GraspWorld> {
        self.world.as_ref()
    }

    /// Control steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// sha256 of the full state: the step counter, the goal, the arm's and wrist's angles,
    /// velocities and targets, the finger targets, and every body's pose and velocity (bit
    /// patterns). Equal hashes ⇔ equal states; what a recorded FPM episode's replay checks.
    pub fn state_hash(&self) -> [u8; 32] {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        h.update((self.step as u64).to_le_bytes());
        for x in self
            .q_arm
            .iter()
            .chain(&self.arm_target)
            .chain(&self.qd_arm)
        {
            h.update(x.to_bits().to_le_bytes());
        }
        let g = &self.goal;
        for x in self
            .q_wrist
            .iter()
            .chain(&self.wrist_target)
            .chain(&self.qd_wrist)
            .chain(&self.finger_target)
            .chain(&g.position)
            .chain(&g.rotation)
            .chain(&g.joints)
        {
            h.update(x.to_bits().to_le_bytes());
        }
        if let Some(w) = &self.world {
            w.hash_bodies(&mut h);
        }
        h.finalize().into()
    }

    /// The hand model.
    pub fn hand(&self) -> &HandModel {
        &self.hand
    }

    /// The goal of the current episode.
    pub fn goal(&self) -> FpmPose {
        self.goal
    }

    /// Starts an episode: `object` placed as the config says from `seed`'s draws (orientation,
    /// then position), the arm at home, the fingers open, toward `goal`. Returns the first
    /// observation.
    pub fn reset(&mut self, object: &TaskObject, goal: FpmPose, seed: u64) -> [f32; FPM_OBS_DIM] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let rotation = if rng.random::<f32>() < self.cfg.random_orientation {
            // Shoemake's uniform quaternion.
            let (u1, u2, u3) = (
                rng.random::<f32>(),
                rng.random::<f32>(),
                rng.random::<f32>(),
            );
            let tau = std::f32::consts::TAU;
            let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
            Rotation::from_xyzw(
                a * (tau * u2).sin(),
                a * (tau * u2).cos(),
                b * (tau * u3).sin(),
                b * (tau * u3).cos(),
            )
            .normalize()
        } else {
            Rotation::IDENTITY
        };
        let [hx, hy] = self.cfg.object_region;
        let xy = [rng.random_range(-hx..=hx), rng.random_range(-hy..=hy)];
        let at = drop_onto_table(
            object,
            rotation,
            xy,
            self.cfg.drop_height,
            &self.cfg.physics,
            self.cfg.settle_steps,
        );
        let aabb = object.shape.compute_local_aabb();
        self.bbox = [
            aabb.mins.x,
            aabb.mins.y,
            aabb.mins.z,
            aabb.maxs.x,
            aabb.maxs.y,
            aabb.maxs.z,
        ];
        let wrist = [0.0; WRIST_JOINTS];
        let palm = self.palm_pose_at(&self.home, &wrist);
        let q0: Vec<f32> = self
            .hand
            .joints
            .iter()
            .map(|j| 0.0f32.clamp(j.lower, j.upper))
            .collect();
        let mut world = GraspWorld::new(
            &self.cfg.physics,
            &self.hand,
            palm,
            &q0,
            vec![object_collider(object)],
            at,
        );
        world.physics.bodies[world.hand.bodies[0]]
            .set_body_type(RigidBodyType::KinematicPositionBased, true);
        self.world = Some(world);
        self.goal = goal;
        self.q_arm = self.home;
        self.arm_target = self.home;
        self.qd_arm = [0.0; ARM_JOINTS];
        self.q_wrist = wrist;
        self.wrist_target = wrist;
        self.qd_wrist = [0.0; WRIST_JOINTS];
        self.finger_target = std::array::from_fn(|j| q0[j]);
        self.step = 0;
        self.observe()
    }

    /// Applies a 26-d action for one control step (layout in the module docs). Entries are
    /// clipped to [−1, 1]; a wrong length or a non-finite entry is an error.
    pub fn step(&mut self, action: &[f32]) -> Result<(FpmStep, [f32; FPM_OBS_DIM])> {
        crate::error::check_action(action, FPM_ACTION_DIM)?;
        if self.world.is_none() {
            return Err(SimError::InvalidInput {
                what: "step".into(),
                message: "reset the environment before stepping".into(),
            });
        }
        let a: [f32; FPM_ACTION_DIM] = std::array::from_fn(|i| action[i].clamp(-1.0, 1.0));
        let dt = 1.0 / self.cfg.control_hz;
        // Arm: the flange pose delta through one DLS step from the current targets.
        let dp =
            Vector3::new(a[0], a[1], a[2]).cast::<f64>() * f64::from(self.cfg.wrist_speed * dt);
        let drot =
            Vector3::new(a[3], a[4], a[5]).cast::<f64>() * f64::from(self.cfg.wrist_turn_rate * dt);
        let w = crate::arm::euler_xyz_rotation_vector(&drot);
        let e = Vector6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z);
        let dq = self.arm.dls_step(&self.arm_target, &e, self.cfg.ik_lambda);
        let mut target = self.arm_target;
        for (t, d) in target.iter_mut().zip(dq.iter()) {
            *t += d;
        }
        self.clamp_arm(&mut target);
        self.arm_target = target;
        // Hand: wrist and finger target deltas.
        let rate = self.cfg.hand_rate * dt;
        for k in 0..WRIST_JOINTS {
            let [lo, hi] = WRIST_LIMITS[k];
            self.wrist_target[k] = (self.wrist_target[k] + a[6 + k] * rate).clamp(lo, hi);
        }
        let world = self.world.as_mut().expect("checked above");
        for (j, joint) in self.hand.joints.iter().enumerate() {
            self.finger_target[j] = match self.cfg.finger_targets {
                FingerTargets::Delta => {
                    (self.finger_target[j] + a[8 + j] * rate).clamp(joint.lower, joint.upper)
                }
                FingerTargets::Absolute => finger_target(a[8 + j], joint.lower, joint.upper),
            };
            world
                .hand
                .set_joint_target(&mut world.physics, j, self.finger_target[j]);
        }
        // Physics: the servos track their targets at their speed limits, the palm follows.
        let h = 1.0 / self.cfg.physics.physics_hz;
        let n = self.cfg.substeps();
        let (q0, w0) = (self.q_arm, self.q_wrist);
        for _ in 0..n {
            for (i, j) in self.arm.joints.iter().enumerate() {
                let step = j.velocity * f64::from(h);
                self.q_arm[i] += (self.arm_target[i] - self.q_arm[i]).clamp(-step, step);
            }
            for k in 0..WRIST_JOINTS {
                let step = WRIST_SPEED * h;
                self.q_wrist[k] += (self.wrist_target[k] - self.q_wrist[k]).clamp(-step, step);
            }
            let palm =
                pose(&(self.base * self.arm.forward(&self.q_arm) * self.wrist(&self.q_wrist)));
            let world = self.world.as_mut().expect("checked above");
            world.physics.bodies[world.hand.bodies[0]].set_next_kinematic_position(palm);
            world.step();
        }
        let span = f64::from(h) * n as f64;
        self.qd_arm = std::array::from_fn(|i| (self.q_arm[i] - q0[i]) / span);
        self.qd_wrist = std::array::from_fn(|k| (self.q_wrist[k] - w0[k]) / span as f32);
        self.step += 1;
        let state = self.state();
        let arm_action = [a[0], a[1], a[2], a[3], a[4], a[5]];
        let reward = fpm_reward(&self.cfg.reward, &state, &self.goal, &arm_action);
        let obs = self.observe_state(&state);
        let w = self.world.as_ref().expect("checked above");
        let o = w.object_pose().translation;
        let [tx, ty, _] = TABLE_HALF_EXTENTS;
        let off_table = o.z < -0.05 || o.x.abs() > tx || o.y.abs() > ty;
        Ok((
            FpmStep {
                reward,
                done: reward.success || off_table || self.step >= self.cfg.episode_length,
                success: reward.success,
                off_table,
            },
            obs,
        ))
    }

    /// The current object pose in the palm frame and finger joint angles (what the goal is
    /// compared with).
    pub fn state(&self) -> FpmPose {
        let w = self.world.as_ref().expect("reset the env first");
        let palm = *w.physics.bodies[w.hand.bodies[0]].position();
        let rel = palm.inv_mul(&w.object_pose());
        let r = rel.rotation;
        FpmPose {
            position: rel.translation.to_array(),
            rotation: [r.x, r.y, r.z, r.w],
            joints: std::array::from_fn(|j| w.hand.joint_angle(&w.physics, &self.hand, j)),
        }
    }

    /// Builds the observation of the current state (layout in [`super::observation`]).
    pub fn observe(&self) -> [f32; FPM_OBS_DIM] {
        self.observe_state(&self.state())
    }

    /// [`Self::observe`] with the current [`Self::state`] already computed.
    fn observe_state(&self, state: &FpmPose) -> [f32; FPM_OBS_DIM] {
        let w = self.world.as_ref().expect("reset the env first");
        let m = &self.hand;
        let mut o = [0.0f32; FPM_OBS_DIM];
        let palm = *w.physics.bodies[w.hand.bodies[0]].position();
        let put_pose = |o: &mut [f32], p: &Pose| {
            o[..3].copy_from_slice(&p.translation.to_array());
            let r = p.rotation;
            o[3..7].copy_from_slice(&[r.x, r.y, r.z, r.w]);
        };
        put_pose(&mut o[layout::PALM_POSE], &palm);
        let norm = |q: f32, lo: f32, hi: f32| 2.0 * (q - lo) / (hi - lo).max(1e-6) - 1.0;
        let (jp, jv) = (layout::JOINT_POS.start, layout::JOINT_VEL.start);
        for (i, j) in self.arm.joints.iter().enumerate() {
            o[jp + i] = norm(self.q_arm[i] as f32, j.lower as f32, j.upper as f32);
            o[jv + i] = 0.2 * self.qd_arm[i] as f32;
        }
        for k in 0..WRIST_JOINTS {
            let [lo, hi] = WRIST_LIMITS[k];
            o[jp + ARM_JOINTS + k] = norm(self.q_wrist[k], lo, hi);
            o[jv + ARM_JOINTS + k] = 0.2 * self.qd_wrist[k];
        }
        for (j, joint) in m.joints.iter().enumerate() {
            let at = ARM_JOINTS + WRIST_JOINTS + j;
            o[jp + at] = norm(state.joints[j], joint.lower, joint.upper);
            o[jv + at] = 0.2 * w.hand.joint_velocity(&w.physics, m, j);
        }
        for (k, tp) in m.fingertips.iter().enumerate() {
            let rb = &w.physics.bodies[w.hand.bodies[tp.body]];
            let p = rb.position() * tp.local;
            let in_palm = palm.inv_mul(&Pose::from_parts(p, rb.position().rotation));
            let t = layout::TIP_POS.start + 3 * k;
            o[t..t + 3].copy_from_slice(&in_palm.translation.to_array());
            let r = in_palm.rotation;
            let t = layout::TIP_ROT.start + 4 * k;
            o[t..t + 4].copy_from_slice(&[r.x, r.y, r.z, r.w]);
            let t = layout::TIP_VEL.start + 6 * k;
            o[t..t + 3].copy_from_slice(&rb.velocity_at_point(p).to_array());
            o[t + 3..t + 6].copy_from_slice(&rb.angvel().to_array());
        }
        let obj = w.object_pose();
        let rel = palm.inv_mul(&obj);
        put_pose(&mut o[layout::OBJECT_IN_PALM], &rel);
        put_pose(&mut o[layout::OBJECT_POSE], &obj);
        let ob = &w.physics.bodies[w.object];
        o[layout::OBJECT_LINVEL].copy_from_slice(&ob.linvel().to_array());
        o[layout::OBJECT_ANGVEL].copy_from_slice(&(ob.angvel() * 0.2).to_array());
        let g = &self.goal;
        let t = layout::GOAL.start;
        o[t..t + 3].copy_from_slice(&g.position);
        o[t + 3..t + 7].copy_from_slice(&g.rotation);
        o[t + 7..t + 25].copy_from_slice(&g.joints);
        let t = layout::ERRORS.start;
        for k in 0..3 {
            o[t + k] = g.position[k] - state.position[k];
        }
        let gq = Rotation::from_xyzw(g.rotation[0], g.rotation[1], g.rotation[2], g.rotation[3]);
        let dq = gq * rel.rotation.inverse();
        o[t + 3..t + 7].copy_from_slice(&[dq.x, dq.y, dq.z, dq.w]);
        for j in 0..FINGER_JOINTS {
            o[t + 7 + j] = g.joints[j] - state.joints[j];
        }
        o[layout::BBOX].copy_from_slice(&self.bbox);
        for v in o.iter_mut() {
            *v = if v.is_finite() {
                v.clamp(-OBS_CLIP, OBS_CLIP)
            } else {
                0.0
            };
        }
        o
    }
}
