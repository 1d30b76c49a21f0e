//! UniDexFPM's functional goals, synthesised instead of retargeted from downloaded human grasps.
//!
//! A goal is a stable grasp on a functional part ([`super::parts`]): the object's pose in the palm
//! frame and the 18 finger joint angles ([`FpmPose`], the `g` of paper sec. III-A). One candidate:
//!
//! 1. draw a part (in turn), a point on it with its outward normal `n`, and a roll about `n`;
//! 2. face the palm's grasping side (palm −y) against `n` and slide the open hand along −n until
//!    one of its colliders is within [`GoalConfig::contact_distance`] of the object (a candidate
//!    whose open hand already intersects the object is dropped);
//! 3. with the object fixed and the palm held, ramp the finger PD targets from an open posture to a
//!    randomised closing synergy and let them settle: the joint angles they stop at are the goal's;
//! 4. keep it only if (a) the contacts resist a force of `m·g` along every axis and the configured
//!    torques ([`WrenchCheck`], a second-order cone program solved by clarabel: force closure
//!    against gravity in any direction) and (b) the simulated grasp holds the object, free and
//!    under gravity, along each of the test directions with the palm fixed (the paper's check):
//!    the object moves less than [`GoalConfig::max_slip`] and turns less than
//!    [`GoalConfig::max_rotation_slip`] in the palm frame.
//!
//! Everything is deterministic from the seed and the object (one ChaCha8 stream per object, the
//! rapier worlds built with `enhanced-determinism`), and each object's goals are cached on disk
//! under a hash of everything they depend on.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::parts::{functional_parts, PartSurface};
use super::reward::{FpmPose, FINGER_JOINTS};
use crate::env::object_collider;
use crate::error::{Result, SimError};
use crate::hand::HandModel;
use crate::objects::{splitmix64, to_hex, ObjectGeometry, ObjectSpec, Split};
use crate::task::TaskObject;
use crate::world::{GraspWorld, PhysicsConfig};
use crate::wrench::{Contact, WrenchCheck};

/// Where the object sits while its goals are synthesised: far above the table, which never
/// touches the hand or the object here.
const OBJECT_AT: [f32; 3] = [0.0, 0.0, 0.6];
/// Step of the approach search (m).
const APPROACH_STEP: f32 = 0.002;
/// The approach stops this far (m) past the sampled surface point at the latest.
const APPROACH_OVERSHOOT: f32 = 0.03;
/// Gravity of the hold test (m/s²).
const GRAVITY: f32 = 9.81;
/// A contact point counts when its gap is at most this (m).
const CONTACT_GAP: f32 = 0.001;

/// The settings of goal synthesis (`[goals]` of a config; every field has a default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalConfig {
    /// Goals kept per object. Default 10 (issue 15: ≥ 10 per object).
    pub per_object: usize,
    /// Candidates tried per object before giving up on reaching `per_object`. Default 120.
    pub max_candidates: usize,
    /// Distance (m) of the palm point from the sampled surface point where the approach starts.
    /// Default 0.06.
    pub standoff: f32,
    /// The approach stops when a hand collider is this close (m) to the object. Default 0.003.
    pub contact_distance: f32,
    /// Range (m) of the grasp point's offset along the fingers from the palm point: positive
    /// offsets move the hand back, so the fingers' bases pass the part's far edge and the fingers
    /// wrap around it. Default [−0.02, 0.06].
    pub finger_shift: [f32; 2],
    /// Largest offset (m) of the grasp point across the palm (palm x), drawn uniformly in ±.
    /// Default 0.02.
    pub lateral_shift: f32,
    /// Physics steps over which the finger targets ramp from open to closed. Default 60.
    pub close_steps: usize,
    /// Physics steps at the closed targets, and again at the squeezing targets, before the grasp
    /// is read. Default 30.
    pub settle_steps: usize,
    /// How far (rad) past the angle a closing joint stopped at its holding target is set, so the
    /// fingers press (PD torque `k·squeeze`). Default 0.4.
    pub squeeze: f32,
    /// Fewest contact points between hand and object. Default 3.
    pub min_contacts: usize,
    /// Fewest distinct hand bodies touching the object. Default 2.
    pub min_bodies: usize,
    /// Largest normal force of one contact in the wrench check (N). Default 10.
    pub max_normal_force: f64,
    /// Force the contacts must resist along every axis, as a multiple of the object's weight.
    /// Default 1.0.
    pub weight_factor: f64,
    /// Torque the contacts must resist about every axis (N m). Default 0.005.
    pub torque_ball: f64,
    /// Gravity directions of the hold test, in the order −z, +z, −x, +x, −y, +y (world frame):
    /// 1 to 6. Default 6.
    pub gravity_directions: usize,
    /// Physics steps of each gravity direction. Default 60 (0.5 s at 120 Hz).
    pub gravity_steps: usize,
    /// Largest motion of the object in the palm frame during a hold test (m). Default 0.02.
    pub max_slip: f32,
    /// Largest rotation of the object in the palm frame during a hold test (rad). Default 0.25.
    pub max_rotation_slip: f32,
}

impl Default for GoalConfig {
    fn default() -> Self {
        GoalConfig {
            per_object: 10,
            max_candidates: 120,
            standoff: 0.1,
            contact_distance: 0.003,
            finger_shift: [-0.015, 0.015],
            lateral_shift: 0.01,
            close_steps: 60,
            settle_steps: 30,
            squeeze: 0.4,
            min_contacts: 3,
            min_bodies: 2,
            max_normal_force: 10.0,
            weight_factor: 1.0,
            torque_ball: 0.005,
            gravity_directions: 6,
            gravity_steps: 60,
            max_slip: 0.05,
            max_rotation_slip: 0.5,
        }
    }
}

fn bad(field: &str, message: String) -> SimError {
    SimError::Config {
        source_name: "goal synthesis ([goals])".into(),
        field: field.into(),
        message,
    }
}

impl GoalConfig {
    /// Checks every field; the error names the field and what was expected.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("per_object", self.per_object),
            ("max_candidates", self.max_candidates),
            ("close_steps", self.close_steps),
            ("min_contacts", self.min_contacts),
            ("min_bodies", self.min_bodies),
            ("gravity_steps", self.gravity_steps),
        ] {
            if v == 0 {
                return Err(bad(field, "expected at least 1".into()));
            }
        }
        if !(1..=6).contains(&self.gravity_directions) {
            return Err(bad(
                "gravity_directions",
                format!("{}: expected 1 to 6", self.gravity_directions),
            ));
        }
        if !(self.finger_shift.iter().all(|v| v.is_finite())
            && self.finger_shift[0] <= self.finger_shift[1])
        {
            return Err(bad(
                "finger_shift",
                format!(
                    "{:?}: expected finite [low, high] with low <= high",
                    self.finger_shift
                ),
            ));
        }
        if !(self.lateral_shift.is_finite() && self.lateral_shift >= 0.0) {
            return Err(bad(
                "lateral_shift",
                format!("{}: expected a finite value >= 0", self.lateral_shift),
            ));
        }
        for (field, v) in [
            ("standoff", self.standoff),
            ("contact_distance", self.contact_distance),
            ("max_slip", self.max_slip),
            ("squeeze", self.squeeze),
            ("max_rotation_slip", self.max_rotation_slip),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("{v}: expected a finite value > 0")));
            }
        }
        for (field, v) in [
            ("max_normal_force", self.max_normal_force),
            ("weight_factor", self.weight_factor),
            ("torque_ball", self.torque_ball),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, format!("{v}: expected a finite value >= 0")));
            }
        }
        Ok(())
    }
}

/// One synthesised goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    /// Object instance name.
    pub object: String,
    /// Its category.
    pub category: String,
    /// Its split (goals inherit their object's).
    pub split: Split,
    /// The functional part grasped.
    pub part: String,
    /// The candidate it came from (0-based, per object).
    pub candidate: usize,
    /// The goal: object pose in the palm frame (m, quaternion `[x, y, z, w]`) and the 18 finger
    /// joint angles (rad, URDF order).
    pub grasp: FpmPose,
    /// The finger PD targets (rad) that hold it (the squeeze past the goal angles).
    pub targets: [f32; FINGER_JOINTS],
    /// Contact points at the grasp.
    pub contacts: usize,
    /// Distinct hand bodies touching the object.
    pub bodies: usize,
    /// The largest total normal force (N) the wrench check needed.
    pub normal_force: f64,
    /// The largest motion (m) and rotation (rad) of the object in the palm frame in the hold test.
    pub slip: [f32; 2],
}

/// Why candidates were dropped, and how many were kept.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SynthesisStats {
    /// Candidates tried.
    pub candidates: usize,
    /// No surface point found on the drawn part.
    pub no_point: usize,
    /// The open hand intersected the object at the start of the approach.
    pub start_collision: usize,
    /// Too few contacts (or hand bodies in contact) after closing.
    pub few_contacts: usize,
    /// The contacts do not resist the required wrenches.
    pub wrench: usize,
    /// The object slipped in the hold test.
    pub slipped: usize,
    /// Goals kept.
    pub accepted: usize,
}

impl SynthesisStats {
    fn add(&mut self, o: &SynthesisStats) {
        self.candidates += o.candidates;
        self.no_point += o.no_point;
        self.start_collision += o.start_collision;
        self.few_contacts += o.few_contacts;
        self.wrench += o.wrench;
        self.slipped += o.slipped;
        self.accepted += o.accepted;
    }
}

/// The goals of one object, as cached.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectGoals {
    /// The cache key (hex SHA-256 of everything the goals depend on).
    pub key: String,
    /// Object instance name.
    pub object: String,
    /// Its category.
    pub category: String,
    /// Its split.
    pub split: Split,
    /// The goals kept (at most `per_object`).
    pub goals: Vec<Goal>,
    /// What happened to the candidates.
    pub stats: SynthesisStats,
}

/// What goal synthesis needs besides the object: the hand, its physics and the settings.
pub struct GoalSynthesis<'a> {
    /// The hand (18 finger joints).
    pub model: &'a HandModel,
    /// A fingerprint of the hand description (e.g. SHA-256 of its URDF text), part of the cache key.
    pub model_fingerprint: [u8; 32],
    /// Physics of the worlds (rate, solver, finger actuators, hand friction).
    pub physics: PhysicsConfig,
    /// The settings.
    pub config: GoalConfig,
    /// Seed of every candidate draw.
    pub seed: u64,
}

/// A posture of the 18 finger joints: open, and a closing synergy drawn per candidate.
fn postures(
    model: &HandModel,
    rng: &mut ChaCha8Rng,
) -> ([f32; FINGER_JOINTS], [f32; FINGER_JOINTS]) {
    let (mut open, mut close) = ([0.0; FINGER_JOINTS], [0.0; FINGER_JOINTS]);
    // The scripted grasp's synergy (fingers hook with the PIP, the thumb swings under the palm
    // toward them), its fractions drawn around the scripted values; the open posture keeps the
    // thumb in the palm's plane (THJ4 near 0) so it does not stop the approach.
    let th5 = rng.random_range(0.0..0.3);
    let th4 = rng.random_range(0.85..1.0);
    let spread = rng.random_range(-0.15..0.15);
    for (j, joint) in model.joints.iter().enumerate().take(FINGER_JOINTS) {
        let name = joint.name.as_str();
        let (o, c) = match &name[name.len().saturating_sub(2)..] {
            _ if name == "THJ5" => (th5, th5),
            _ if name == "THJ4" => (0.1, th4),
            _ if name == "THJ3" => (0.707, 0.707),
            _ if name == "THJ2" => (0.45, rng.random_range(0.6..0.85)),
            _ if name == "THJ1" => (0.5, rng.random_range(0.8..1.0)),
            _ if name == "LFJ5" => (0.0, rng.random_range(0.0..0.5)),
            "J4" => (0.5, 0.5 + spread),
            "J3" => (0.14, rng.random_range(0.3..0.8)),
            "J2" => (0.0, rng.random_range(0.7..1.0)),
            _ => (0.5, 0.5),
        };
        let f = |x: f32| joint.lower + x * (joint.upper - joint.lower);
        open[j] = f(o);
        close[j] = f(c);
    }
    (open, close)
}

/// The palm rotation whose grasping side (−y) faces along −`n` (into the object), with the fingers
/// (+z) at angle `roll` about `n`.
fn palm_facing(n: Vector, roll: f32) -> Rotation {
    let y = n.normalize();
    let reference = if y.x.abs() < 0.9 {
        Vector::X
    } else {
        Vector::Y
    };
    let t1 = reference.cross(y).normalize();
    let t2 = y.cross(t1);
    let z = t1 * roll.cos() + t2 * roll.sin();
    let x = y.cross(z);
    Rotation::from_mat3(&rapier3d::math::Matrix::from_cols(x, y, z))
}

/// The palm point of the released reward (palm frame): the grasp centre the approach aims at.
const PALM_POINT: Vector = Vector::new(0.0, -0.02, 0.08);

/// The hand's collider shapes and their poses relative to the palm with the fingers at `q`.
fn hand_shapes(model: &HandModel, physics: &PhysicsConfig, q: &[f32]) -> Vec<(Pose, SharedShape)> {
    let w = GraspWorld::new(
        physics,
        model,
        Pose::IDENTITY,
        q,
        Vec::new(),
        Pose::IDENTITY,
    );
    let palm = *w.physics.bodies[w.hand.bodies[0]].position();
    w.hand
        .colliders
        .iter()
        .flatten()
        .map(|&c| {
            let col = &w.physics.colliders[c];
            (palm.inv_mul(col.position()), col.shared_shape().clone())
        })
        .collect()
}

/// Smallest distance (m) between the hand at palm pose `palm` and the object at `object_pose`
/// (0 when they touch or overlap).
fn hand_distance(
    shapes: &[(Pose, SharedShape)],
    palm: &Pose,
    object: &TaskObject,
    at: &Pose,
) -> f32 {
    shapes
        .iter()
        .map(|(rel, s)| {
            rapier3d::parry::query::distance(&(*palm * *rel), s.as_ref(), at, object.shape.as_ref())
                .map(|d| d.distance)
                .unwrap_or(0.0)
        })
        .fold(f32::INFINITY, f32::min)
}

/// The open posture whose hand shapes (relative to the palm) were last computed, and those shapes.
type OpenHand = (Vec<f32>, Vec<(Pose, SharedShape)>);

/// One part while its candidates are drawn.
struct Part<'a> {
    name: &'static str,
    surface: &'a PartSurface<'a>,
    cloud: &'a [[f32; 3]],
}

/// Seed of the points that centre the hand on a part.
const CLOUD_SEED: u64 = 0x9a27_c10d;

enum Outcome {
    NoPoint,
    StartCollision,
    FewContacts,
    Wrench,
    Slipped,
    Kept(Box<Goal>),
}

impl GoalSynthesis<'_> {
    /// The cache key of `spec`'s goals: SHA-256 of the object, the hand, the physics, the settings,
    /// the seed and this synthesis' version.
    pub fn key(&self, spec: &ObjectSpec) -> String {
        let mut h = Sha256::new();
        h.update(b"unidex/fpm-goals/v1");
        h.update(spec.content_hash());
        h.update(self.model_fingerprint);
        h.update(serde_json::to_vec(&self.physics).unwrap_or_default());
        h.update(serde_json::to_vec(&self.config).unwrap_or_default());
        h.update(self.seed.to_le_bytes());
        to_hex(&h.finalize())
    }

    /// The goals of one object (`geometry` built from `spec`), synthesised now.
    pub fn synthesize(&self, spec: &ObjectSpec, geometry: &ObjectGeometry) -> Result<ObjectGoals> {
        self.config.validate()?;
        if self.model.joints.len() != FINGER_JOINTS {
            return Err(SimError::InvalidInput {
                what: "hand model".into(),
                message: format!(
                    "goal synthesis needs {FINGER_JOINTS} finger joints, the hand has {}",
                    self.model.joints.len()
                ),
            });
        }
        let object = TaskObject::new(
            &spec.name,
            &spec.category_name,
            geometry.shape.clone(),
            spec.mass,
            spec.friction,
        )?;
        let parts = functional_parts(&spec.params, geometry);
        let surfaces: Vec<PartSurface> = parts
            .iter()
            .map(|p| PartSurface::new(&geometry.mesh, p.region))
            .collect();
        // 128 points of each part (their own stream), to centre the hand on it.
        let clouds: Vec<Vec<[f32; 3]>> = surfaces
            .iter()
            .map(|s| {
                let mut rng = ChaCha8Rng::seed_from_u64(CLOUD_SEED);
                (0..128)
                    .filter_map(|_| s.sample(256, &mut rng).map(|(p, _)| p))
                    .collect()
            })
            .collect();
        let hash = spec.content_hash();
        let mut rng = ChaCha8Rng::seed_from_u64(splitmix64(
            self.seed ^ u64::from_le_bytes(hash[..8].try_into().expect("8 bytes")),
        ));
        let mut out = ObjectGoals {
            key: self.key(spec),
            object: spec.name.clone(),
            category: spec.category_name.clone(),
            split: spec.split,
            goals: Vec::new(),
            stats: SynthesisStats::default(),
        };
        let mut open_shapes: Option<OpenHand> = None;
        for candidate in 0..self.config.max_candidates {
            if out.goals.len() >= self.config.per_object {
                break;
            }
            out.stats.candidates += 1;
            let k = candidate % parts.len();
            let part = Part {
                name: parts[k].name,
                surface: &surfaces[k],
                cloud: &clouds[k],
            };
            match self.candidate(&object, &part, candidate, &mut rng, &mut open_shapes, spec) {
                Outcome::NoPoint => out.stats.no_point += 1,
                Outcome::StartCollision => out.stats.start_collision += 1,
                Outcome::FewContacts => out.stats.few_contacts += 1,
                Outcome::Wrench => out.stats.wrench += 1,
                Outcome::Slipped => out.stats.slipped += 1,
                Outcome::Kept(g) => {
                    out.stats.accepted += 1;
                    out.goals.push(*g);
                }
            }
        }
        Ok(out)
    }

    fn candidate(
        &self,
        object: &TaskObject,
        part: &Part<'_>,
        candidate: usize,
        rng: &mut ChaCha8Rng,
        open_shapes: &mut Option<OpenHand>,
        spec: &ObjectSpec,
    ) -> Outcome {
        let cfg = &self.config;
        // Every draw of the candidate comes first, so its outcome never shifts later candidates'.
        let point = part.surface.sample(256, rng);
        let roll = rng.random_range(0.0..std::f32::consts::TAU);
        let shift = Vector::new(
            rng.random_range(-cfg.lateral_shift..=cfg.lateral_shift),
            0.0,
            rng.random_range(cfg.finger_shift[0]..=cfg.finger_shift[1]),
        );
        let (open, close) = postures(self.model, rng);
        let Some((p, n)) = point else {
            return Outcome::NoPoint;
        };
        let at = Pose::from_translation(Vector::from(OBJECT_AT));
        let (p, n) = (at * Vector::from(p), Vector::from(n));
        let rot = palm_facing(n, roll);
        // Centre the hand on the part's extent along the fingers and across the palm, so the
        // part lies between the thumb and the fingers (then the drawn offset).
        let (zw, xw) = (rot * Vector::Z, rot * Vector::X);
        let span = |axis: Vector| {
            let (lo, hi) = part
                .cloud
                .iter()
                .map(|q| (at * Vector::from(*q) - p).dot(axis))
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| {
                    (l.min(v), h.max(v))
                });
            if lo.is_finite() {
                0.5 * (lo + hi)
            } else {
                0.0
            }
        };
        let p = p + zw * span(zw) + xw * span(xw);
        // The open hand's shapes relative to the palm (the open posture varies with the thumb's
        // pre-shape, so they are rebuilt when it changes).
        if open_shapes
            .as_ref()
            .is_none_or(|(q, _)| q.as_slice() != open.as_slice())
        {
            *open_shapes = Some((open.to_vec(), hand_shapes(self.model, &self.physics, &open)));
        }
        let shapes = &open_shapes.as_ref().expect("set above").1;
        let palm_at = |s: f32| Pose::from_parts(p + n * s - rot * (PALM_POINT - shift), rot);
        if hand_distance(shapes, &palm_at(cfg.standoff), object, &at) <= 0.0 {
            return Outcome::StartCollision;
        }
        let mut s = cfg.standoff;
        while s > -APPROACH_OVERSHOOT
            && hand_distance(shapes, &palm_at(s - APPROACH_STEP), object, &at)
                > cfg.contact_distance
        {
            s -= APPROACH_STEP;
        }
        let palm = palm_at(s - APPROACH_STEP);
        let palm = if hand_distance(shapes, &palm, object, &at) <= 0.0 {
            palm_at(s)
        } else {
            palm
        };

        // Close on the fixed object with the palm held.
        let mut w = GraspWorld::new(
            &self.physics,
            self.model,
            palm,
            &open,
            vec![object_collider(object)],
            at,
        );
        w.physics.gravity = Vector::ZERO;
        w.physics.bodies[w.hand.bodies[0]]
            .set_body_type(RigidBodyType::KinematicPositionBased, true);
        w.physics.bodies[w.object].set_body_type(RigidBodyType::Fixed, true);
        // Contacts between the held palm and the fixed object are computed too (rapier skips
        // kinematic-fixed pairs by default), so the palm's contacts enter the wrench check.
        for &c in &w.object_colliders {
            w.physics.colliders[c].set_active_collision_types(
                ActiveCollisionTypes::default() | ActiveCollisionTypes::KINEMATIC_FIXED,
            );
        }
        for t in 0..cfg.close_steps + cfg.settle_steps {
            let f = ((t + 1) as f32 / cfg.close_steps as f32).min(1.0);
            for j in 0..FINGER_JOINTS {
                w.hand
                    .set_joint_target(&mut w.physics, j, open[j] + f * (close[j] - open[j]));
            }
            w.step();
        }
        // Squeeze: every closing joint's target goes `squeeze` past where the joint stopped, so the
        // fingers press on the object instead of resting where they reached their targets.
        let mut hold = close;
        for j in 0..FINGER_JOINTS {
            let joint = &self.model.joints[j];
            let dir = (close[j] - open[j]).signum() * f32::from(u8::from(close[j] != open[j]));
            let q = w.hand.joint_angle(&w.physics, self.model, j);
            hold[j] = (q + dir * cfg.squeeze).clamp(joint.lower, joint.upper);
            w.hand.set_joint_target(&mut w.physics, j, hold[j]);
        }
        for _ in 0..cfg.settle_steps {
            w.step();
        }
        let contacts = self.contacts(&w);
        let bodies = {
            let mut b: Vec<usize> = contacts.iter().map(|c| c.0).collect();
            b.sort_unstable();
            b.dedup();
            b.len()
        };
        if contacts.len() < cfg.min_contacts || bodies < cfg.min_bodies {
            return Outcome::FewContacts;
        }
        let points: Vec<Contact> = contacts.iter().map(|c| c.1).collect();
        let mass = f64::from(object.mass);
        let check = WrenchCheck {
            friction: 0.5 * f64::from(self.physics.actuators.hand_friction + object.friction),
            max_normal_force: cfg.max_normal_force,
            force_ball: cfg.weight_factor * mass * f64::from(GRAVITY),
            torque_ball: cfg.torque_ball,
        };
        let com = at.translation.to_array().map(f64::from);
        let report = match check.check(&points, mass, com, [0.0; 3]) {
            Ok(r) if r.resists => r,
            _ => return Outcome::Wrench,
        };
        let q: [f32; FINGER_JOINTS] =
            std::array::from_fn(|j| w.hand.joint_angle(&w.physics, self.model, j));
        let rel0 = palm.inv_mul(&w.object_pose());

        // The hold test: the object free under gravity along each direction in turn.
        w.physics.bodies[w.object].set_body_type(RigidBodyType::Dynamic, true);
        let dirs = [
            -Vector::Z,
            Vector::Z,
            -Vector::X,
            Vector::X,
            -Vector::Y,
            Vector::Y,
        ];
        let mut slip = [0.0f32; 2];
        for d in &dirs[..cfg.gravity_directions] {
            w.physics.gravity = *d * GRAVITY;
            for _ in 0..cfg.gravity_steps {
                w.step();
            }
            let rel = palm.inv_mul(&w.object_pose());
            let moved = (rel.translation - rel0.translation).length();
            let turned = (rel.rotation * rel0.rotation.inverse())
                .to_axis_angle()
                .1
                .abs();
            let turned = turned.min(std::f32::consts::TAU - turned);
            slip = [slip[0].max(moved), slip[1].max(turned)];
            if !(moved <= cfg.max_slip && turned <= cfg.max_rotation_slip) {
                return Outcome::Slipped;
            }
            let body = &mut w.physics.bodies[w.object];
            body.set_position(palm * rel0, true);
            body.set_linvel(Vector::ZERO, true);
            body.set_angvel(Vector::ZERO, true);
        }
        let r = rel0.rotation;
        Outcome::Kept(Box::new(Goal {
            object: spec.name.clone(),
            category: spec.category_name.clone(),
            split: spec.split,
            part: part.name.into(),
            candidate,
            grasp: FpmPose {
                position: rel0.translation.to_array(),
                rotation: [r.x, r.y, r.z, r.w],
                joints: q,
            },
            targets: hold,
            contacts: points.len(),
            bodies,
            normal_force: report.max_total_normal_force,
            slip,
        }))
    }

    /// Hand-object contact points of the last step, as (hand body index, contact pushing into the
    /// object), in the order rapier reports them.
    fn contacts(&self, w: &GraspWorld) -> Vec<(usize, Contact)> {
        let mut out = Vec::new();
        for (b, cs) in w.hand.colliders.iter().enumerate() {
            for &c in cs {
                for pair in w.physics.narrow_phase.contact_pairs_with(c) {
                    let other = if pair.collider1 == c {
                        pair.collider2
                    } else {
                        pair.collider1
                    };
                    if !w.object_colliders.contains(&other) {
                        continue;
                    }
                    // The manifold normal points from collider 1 to collider 2.
                    let sign = if pair.collider1 == c { 1.0 } else { -1.0 };
                    let c1 = &w.physics.colliders[pair.collider1];
                    for m in pair.manifolds() {
                        for pt in &m.points {
                            if pt.dist > CONTACT_GAP {
                                continue;
                            }
                            let at: Vector = *c1.position() * pt.local_p1;
                            let n = m.data.normal * sign;
                            out.push((
                                b,
                                Contact {
                                    point: at.to_array().map(f64::from),
                                    normal: n.to_array().map(f64::from),
                                },
                            ));
                        }
                    }
                }
            }
        }
        out
    }

    /// The goals of `spec`, read from `cache_dir` when a file with their key is there, else
    /// synthesised and written there (to a temporary name, then renamed).
    pub fn cached(
        &self,
        spec: &ObjectSpec,
        geometry_cache: Option<&Path>,
        cache_dir: &Path,
    ) -> Result<ObjectGoals> {
        let key = self.key(spec);
        let path = cache_file(cache_dir, &spec.name, &key);
        if let Ok(text) = std::fs::read_to_string(&path) {
            match serde_json::from_str::<ObjectGoals>(&text) {
                Ok(g) if g.key == key => return Ok(g),
                _ => {} // unreadable or stale: synthesise again and overwrite
            }
        }
        let geometry = spec.geometry(geometry_cache)?;
        let goals = self.synthesize(spec, &geometry)?;
        std::fs::create_dir_all(cache_dir).map_err(|e| SimError::io(cache_dir, e))?;
        let tmp = path.with_extension("json.tmp");
        let text = serde_json::to_string(&goals).map_err(|e| SimError::InvalidInput {
            what: "goals".into(),
            message: e.to_string(),
        })?;
        std::fs::write(&tmp, text).map_err(|e| SimError::io(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| SimError::io(&path, e))?;
        Ok(goals)
    }
}

/// The cache file of one object's goals.
pub fn cache_file(dir: &Path, object: &str, key: &str) -> PathBuf {
    dir.join(format!("{object}-{}.json", &key[..16]))
}

/// Totals over many objects' goals: per category and split, goals kept, and the candidates' fate.
pub fn summarize(all: &[ObjectGoals]) -> (SynthesisStats, Vec<(String, Split, usize, usize)>) {
    let mut total = SynthesisStats::default();
    let mut rows: Vec<(String, Split, usize, usize)> = Vec::new();
    for o in all {
        total.add(&o.stats);
        match rows
            .iter_mut()
            .find(|r| r.0 == o.category && r.1 == o.split)
        {
            Some(r) => {
                r.2 += 1;
                r.3 += o.goals.len();
            }
            None => rows.push((o.category.clone(), o.split, 1, o.goals.len())),
        }
    }
    (total, rows)
}
