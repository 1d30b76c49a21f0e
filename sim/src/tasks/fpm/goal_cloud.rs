//! The point cloud of a goal grasp (UniDexFPM sec. IV-A, goal clustering): the hand with its fingers
//! at the goal's joint angles and the object at the goal's pose in the palm frame, seen by the five
//! cameras of the vision rig and farthest-point sampled, in the palm frame. The goal clustering
//! encodes these clouds with the point-cloud autoencoder and groups them by K-Means.

use rapier3d::math::{Pose, Rotation, Vector};

use super::goals::Goal;
use crate::env::object_collider;
use crate::error::{Result, SimError};
use crate::hand::HandModel;
use crate::task::TaskObject;
use crate::vision::{render_point_cloud, VisionConfig, VisionScratch};
use crate::world::{palm_down_pose, GraspWorld, PhysicsConfig};

/// Where the palm is put to render a goal (m): palm down above the table centre, high enough that
/// no object of the library under it reaches the table (whose points the crop drops).
pub const GOAL_RENDER_WRIST: [f32; 3] = [0.0, 0.0, 0.45];

/// The cloud of `goal` on `object`: the first `points` points of the farthest-point order of the
/// rendered hand + object cloud (repeated cyclically when the cameras see fewer), in the palm frame
/// (m), flat `[points · 3]`. Deterministic; `scratch` only holds buffers. An error names the goal
/// when the cameras see nothing of it.
pub fn goal_cloud(
    model: &HandModel,
    physics: &PhysicsConfig,
    object: &TaskObject,
    goal: &Goal,
    vision: &VisionConfig,
    points: usize,
    scratch: &mut VisionScratch,
) -> Result<Vec<f32>> {
    let [x, y, z] = GOAL_RENDER_WRIST;
    let palm = palm_down_pose(Vector::new(x, y, z));
    let [qx, qy, qz, qw] = goal.grasp.rotation;
    let rel = Pose::from_parts(
        Vector::from_array(goal.grasp.position),
        Rotation::from_xyzw(qx, qy, qz, qw).normalize(),
    );
    let q: Vec<f32> = (0..model.joints.len())
        .map(|j| goal.grasp.joints.get(j).copied().unwrap_or(0.0))
        .collect();
    let world = GraspWorld::new(
        physics,
        model,
        palm,
        &q,
        vec![object_collider(object)],
        palm * rel,
    );
    let cloud = render_point_cloud(&world, vision, 0, scratch);
    if cloud.valid == 0 {
        return Err(SimError::Config {
            source_name: "goals.json".into(),
            field: "grasp".into(),
            message: format!(
                "the cameras see nothing of goal {} of {} (part {})",
                goal.candidate, goal.object, goal.part
            ),
        });
    }
    let mut out = Vec::with_capacity(points * 3);
    for i in 0..points {
        let p = cloud.points[i % cloud.valid];
        let local = palm.inverse_transform_point(Vector::from_array(p));
        out.extend_from_slice(&local.to_array());
    }
    Ok(out)
}
