//! Whether a goal grasp can be reached without moving the object first (a diagnostic of a goal
//! set, not in the paper): with the object at rest on the table in its library pose, the palm
//! where the goal puts it and the fingers at the goal's joints, how far above the table top the
//! lowest point of the hand is. A goal whose hand would go through the table needs the object
//! turned or lifted first: the pre-grasp manipulation the FPM task is about; the others are
//! reached by the arm and fingers alone.

use rapier3d::math::{Pose, Rotation, Vector};

use super::env::{FpmEnv, FpmEnvConfig};
use super::reward::FpmPose;
use crate::env::object_collider;
use crate::hand::HandModel;
use crate::task::TaskObject;
use crate::world::{drop_onto_table, GraspWorld};

/// The lowest point (m; the table top is z = 0) of the hand's collider bounding boxes at `goal`,
/// `object` dropped at the table centre in its library pose as an FPM reset without random
/// orientation places it (`cfg`'s drop height, settling and physics). Negative: the goal's hand
/// would go through the table. Deterministic.
pub fn goal_clearance_at_rest(
    model: &HandModel,
    cfg: &FpmEnvConfig,
    object: &TaskObject,
    goal: &FpmPose,
) -> f32 {
    let (at, palm) = goal_palm_at_rest(cfg, object, goal);
    let q: Vec<f32> = (0..model.joints.len())
        .map(|j| goal.joints.get(j).copied().unwrap_or(0.0))
        .collect();
    let world = GraspWorld::new(
        &cfg.physics,
        model,
        palm,
        &q,
        vec![object_collider(object)],
        at,
    );
    world
        .hand
        .colliders
        .iter()
        .flatten()
        .map(|&c| world.physics.colliders[c].compute_aabb().mins.z)
        .fold(f32::INFINITY, f32::min)
}

/// The object's pose at rest (dropped at the table centre in its library pose, as
/// [`goal_clearance_at_rest`]) and the palm pose `goal` puts the hand at around it, both in the
/// world.
pub fn goal_palm_at_rest(cfg: &FpmEnvConfig, object: &TaskObject, goal: &FpmPose) -> (Pose, Pose) {
    let at = drop_onto_table(
        object,
        Rotation::IDENTITY,
        [0.0, 0.0],
        cfg.drop_height,
        &cfg.physics,
        cfg.settle_steps,
    );
    let [qx, qy, qz, qw] = goal.rotation;
    let rel = Pose::from_parts(
        Vector::from_array(goal.position),
        Rotation::from_xyzw(qx, qy, qz, qw).normalize(),
    );
    (at, at * rel.inverse())
}

/// How close the rig of `env` can bring its palm to where `goal` puts it with `object` at rest
/// ([`goal_palm_at_rest`], [`FpmEnv::palm_reach`]): the remaining (position m, rotation rad).
/// A goal with a large residual cannot be reached at the centre placement by any policy.
pub fn goal_reach_at_rest(env: &FpmEnv, object: &TaskObject, goal: &FpmPose) -> (f64, f64) {
    let (_, palm) = goal_palm_at_rest(env.config(), object, goal);
    env.palm_reach(&palm)
}
