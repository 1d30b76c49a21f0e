//! Minimal JSON encodings of the Foxglove schemas the logs use.

use rapier3d::math::Pose;
use serde_json::{json, Value};

use super::RecordedEnv;
use crate::hand::HandShape;
use crate::objects::ObjectShape;
use crate::tasks::fpm::FpmPose;
use crate::vision::PointCloud;

/// JSON schema text for a schema name (Foxglove matches on the name; the schema
/// documents the fields we write).
pub fn schema(name: &str) -> Vec<u8> {
    let s = match name {
        "foxglove.FrameTransforms" => {
            json!({"type":"object","properties":{"transforms":{"type":"array"}}})
        }
        "foxglove.PointCloud" => {
            json!({"type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},
                "pose":{"type":"object"},"point_stride":{"type":"integer"},"fields":{"type":"array"},
                "data":{"type":"string","contentEncoding":"base64"}}})
        }
        "foxglove.SceneUpdate" => {
            json!({"type":"object","properties":{"deletions":{"type":"array"},"entities":{"type":"array"}}})
        }
        _ => json!({"type":"object"}),
    };
    serde_json::to_vec(&s).expect("static schema")
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn pose(p: &Pose) -> Value {
    let (t, r) = (p.translation, p.rotation);
    json!({"position":{"x":t.x,"y":t.y,"z":t.z},"orientation":{"x":r.x,"y":r.y,"z":r.z,"w":r.w}})
}

/// Frame name of hand body `i`.
pub fn body_frame(env: &dyn RecordedEnv, i: usize) -> String {
    env.model().bodies[i].name.clone()
}

/// `foxglove.FrameTransforms` with every hand body and the object relative to `world`.
pub fn frame_transforms(env: &dyn RecordedEnv, ns: u64) -> Value {
    let w = env.world().expect("reset first");
    let mut tfs = Vec::new();
    for (i, h) in w.hand.bodies.iter().enumerate() {
        let p = w.physics.bodies[*h].position();
        tfs.push(json!({"timestamp":time(ns),"parent_frame_id":"world","child_frame_id":body_frame(env, i),
            "translation":{"x":p.translation.x,"y":p.translation.y,"z":p.translation.z},
            "rotation":{"x":p.rotation.x,"y":p.rotation.y,"z":p.rotation.z,"w":p.rotation.w}}));
    }
    let p = w.object_pose();
    tfs.push(
        json!({"timestamp":time(ns),"parent_frame_id":"world","child_frame_id":"object",
        "translation":{"x":p.translation.x,"y":p.translation.y,"z":p.translation.z},
        "rotation":{"x":p.rotation.x,"y":p.rotation.y,"z":p.rotation.z,"w":p.rotation.w}}),
    );
    json!({ "transforms": tfs })
}

fn entity(
    frame: &str,
    id: &str,
    cubes: Vec<Value>,
    spheres: Vec<Value>,
    cylinders: Vec<Value>,
    triangles: Vec<Value>,
) -> Value {
    json!({"timestamp":time(0),"frame_id":frame,"id":id,"lifetime":time(0),"frame_locked":true,"metadata":[],
        "arrows":[],"cubes":cubes,"spheres":spheres,"cylinders":cylinders,"lines":[],"triangles":triangles,"texts":[],"models":[]})
}

fn size(x: f32, y: f32, z: f32) -> Value {
    json!({"x":x,"y":y,"z":z})
}

/// A hand body's shapes as Foxglove cubes, spheres and cylinders, each at `at` × its pose in the
/// body frame (a capsule: its cylinder and two end spheres).
fn body_shapes(
    b: &crate::hand::HandBody,
    at: &Pose,
    color: &Value,
) -> (Vec<Value>, Vec<Value>, Vec<Value>) {
    let (mut cubes, mut spheres, mut cyls) = (vec![], vec![], vec![]);
    for (p, s) in &b.shapes {
        let p = *at * *p;
        match *s {
            HandShape::Cuboid { half_extents: h } => cubes.push(json!({"pose":pose(&p),"size":size(2.0*h.x,2.0*h.y,2.0*h.z),"color":color})),
            HandShape::Ball { radius } => spheres.push(json!({"pose":pose(&p),"size":size(2.0*radius,2.0*radius,2.0*radius),"color":color})),
            HandShape::CapsuleZ { half_height, radius } | HandShape::CylinderZ { half_height, radius } => {
                cyls.push(json!({"pose":pose(&p),"size":size(2.0*radius,2.0*radius,2.0*half_height),"bottom_scale":1.0,"top_scale":1.0,"color":color}));
                if matches!(s, HandShape::CapsuleZ { .. }) {
                    for sgn in [-1.0f32, 1.0] {
                        let end = p * Pose::from_translation(rapier3d::math::Vector::new(0.0, 0.0, sgn * half_height));
                        spheres.push(json!({"pose":pose(&end),"size":size(2.0*radius,2.0*radius,2.0*radius),"color":color}));
                    }
                }
            }
        }
    }
    (cubes, spheres, cyls)
}

/// `foxglove.SceneUpdate` drawing the table, the hand shapes and the object.
pub fn scene(env: &dyn RecordedEnv, object: &ObjectShape) -> Value {
    let skin = json!({"r":0.85,"g":0.7,"b":0.55,"a":1.0});
    let mut entities = Vec::new();
    let [hx, hy, hz] = crate::world::TABLE_HALF_EXTENTS;
    entities.push(entity("world", "table", vec![json!({"pose":pose(&Pose::from_translation(rapier3d::math::Vector::new(0.0,0.0,-hz))),"size":size(2.0*hx,2.0*hy,2.0*hz),"color":{"r":0.4,"g":0.3,"b":0.2,"a":1.0}})], vec![], vec![], vec![]));
    for (i, b) in env.model().bodies.iter().enumerate() {
        let (cubes, spheres, cyls) = body_shapes(b, &Pose::IDENTITY, &skin);
        entities.push(entity(
            &body_frame(env, i),
            &format!("hand/{}", b.name),
            cubes,
            spheres,
            cyls,
            vec![],
        ));
    }
    entities.push(entity(
        "object",
        "object",
        vec![],
        vec![],
        vec![],
        vec![triangles(object, &Pose::IDENTITY, 1.0)],
    ));
    json!({"deletions":[],"entities":entities})
}

/// The object as a triangle list of its collision shape's mesh at `at`, with opacity `alpha`.
fn triangles(object: &ObjectShape, at: &Pose, alpha: f32) -> Value {
    let mut points = Vec::new();
    if let Some(s) = object.to_shared_shape() {
        let (vtx, idx) = mesh_of(&s);
        for t in idx {
            for k in t {
                let v = vtx[k as usize];
                points.push(json!({"x":v[0],"y":v[1],"z":v[2]}));
            }
        }
    }
    json!({"pose":pose(at),"points":points,"color":{"r":0.2,"g":0.5,"b":0.9,"a":alpha},"colors":[],"indices":[]})
}

/// `foxglove.SceneUpdate` of an FPM goal, translucent in the palm frame (the hand's first body):
/// the object at the goal's pose (`goal/object`) and the hand with its fingers at the goal's joint
/// angles (`goal/hand/BODY`), so a rollout shows the grasp it must reach.
pub fn goal_scene(env: &dyn RecordedEnv, object: &ObjectShape, goal: &FpmPose) -> Value {
    let [x, y, z] = goal.position;
    let [qx, qy, qz, qw] = goal.rotation;
    let at = Pose::from_parts(
        rapier3d::math::Vector::new(x, y, z),
        rapier3d::math::Rotation::from_xyzw(qx, qy, qz, qw).normalize(),
    );
    let palm = body_frame(env, 0);
    let mut entities = vec![entity(
        &palm,
        "goal/object",
        vec![],
        vec![],
        vec![],
        vec![triangles(object, &at, 0.35)],
    )];
    // The hand's body poses at the goal's joints, relative to the palm (forward kinematics of a
    // world built with the palm at the origin).
    let model = env.model();
    let q: Vec<f32> = (0..model.joints.len())
        .map(|j| goal.joints.get(j).copied().unwrap_or(0.0))
        .collect();
    let world = crate::world::GraspWorld::new(
        &crate::world::PhysicsConfig::default(),
        model,
        Pose::IDENTITY,
        &q,
        vec![],
        Pose::from_translation(rapier3d::math::Vector::new(0.0, 0.0, -10.0)),
    );
    let ghost = json!({"r":0.3,"g":0.9,"b":0.4,"a":0.35});
    for (i, b) in model.bodies.iter().enumerate() {
        let rel = *world.physics.bodies[world.hand.bodies[i]].position();
        let (cubes, spheres, cyls) = body_shapes(b, &rel, &ghost);
        entities.push(entity(
            &palm,
            &format!("goal/hand/{}", b.name),
            cubes,
            spheres,
            cyls,
            vec![],
        ));
    }
    json!({"deletions":[],"entities":entities})
}

/// Triangle mesh of a parry shape (compounds: all parts in the object frame).
fn mesh_of(s: &rapier3d::parry::shape::SharedShape) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    use rapier3d::parry::shape::TypedShape;
    let (mut v, mut i) = (Vec::new(), Vec::new());
    let mut push = |pv: Vec<rapier3d::math::Vector>, pi: Vec<[u32; 3]>, pose: &Pose| {
        let base = v.len() as u32;
        v.extend(pv.into_iter().map(|p| {
            let q = *pose * p;
            [q.x, q.y, q.z]
        }));
        i.extend(
            pi.into_iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    };
    match s.as_typed_shape() {
        TypedShape::Compound(c) => {
            for (p, part) in c.shapes() {
                if let Some((pv, pi)) = (**part).to_trimesh_opt() {
                    push(pv, pi, p);
                }
            }
        }
        _ => {
            if let Some((pv, pi)) = (**s).to_trimesh_opt() {
                push(pv, pi, &Pose::IDENTITY);
            }
        }
    }
    (v, i)
}

/// Converts shapes that parry can triangulate.
trait ToTrimeshOpt {
    fn to_trimesh_opt(&self) -> Option<(Vec<rapier3d::math::Vector>, Vec<[u32; 3]>)>;
}

impl ToTrimeshOpt for dyn rapier3d::parry::shape::Shape {
    fn to_trimesh_opt(&self) -> Option<(Vec<rapier3d::math::Vector>, Vec<[u32; 3]>)> {
        use rapier3d::parry::shape::TypedShape;
        Some(match self.as_typed_shape() {
            TypedShape::Cuboid(c) => c.to_trimesh(),
            TypedShape::Ball(b) => b.to_trimesh(12, 12),
            TypedShape::Cylinder(c) => c.to_trimesh(16),
            TypedShape::Cone(c) => c.to_trimesh(16),
            TypedShape::Capsule(c) => c.to_trimesh(12, 8),
            TypedShape::ConvexPolyhedron(c) => c.to_trimesh(),
            _ => return None,
        })
    }
}

/// Bytes per point in [`point_cloud`] messages: x, y, z, label as little-endian f32.
pub const POINT_STRIDE: usize = 16;

/// `foxglove.PointCloud` of the valid (non-padding) points of `cloud` in the world
/// frame, with fields x, y, z (m) and label (1 hand, 2 object), all FLOAT32 (type 7).
pub fn point_cloud(cloud: &PointCloud, ns: u64) -> Value {
    let mut data = Vec::with_capacity(cloud.valid * POINT_STRIDE);
    for (p, l) in cloud.points.iter().zip(&cloud.labels).take(cloud.valid) {
        for v in [p[0], p[1], p[2], l.value()] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let field = |name: &str, offset: usize| json!({"name": name, "offset": offset, "type": 7});
    json!({"timestamp": time(ns), "frame_id": "world", "pose": pose(&Pose::IDENTITY),
        "point_stride": POINT_STRIDE,
        "fields": [field("x", 0), field("y", 4), field("z", 8), field("label", 12)],
        "data": base64(&data)})
}

/// Standard base64 (RFC 4648, with padding): how Foxglove's JSON encoding carries bytes.
pub fn base64(bytes: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ABC[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::base64;

    #[test]
    fn base64_matches_rfc4648_test_vectors() {
        for (input, want) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(input.as_bytes()), want);
        }
    }
}

#[cfg(test)]
mod goal_scene_tests {
    use std::sync::Arc;

    use super::*;
    use crate::arm::ArmModel;
    use crate::config::asset_path;
    use crate::hand::HandModel;
    use crate::tasks::fpm::{FpmEnv, FpmEnvConfig};

    /// The goal scene draws the object and every hand body in the palm frame, the palm itself at
    /// the frame's origin and a finger body displaced by the goal's joint angles.
    #[test]
    fn the_goal_scene_draws_the_goal_hand_in_the_palm_frame() {
        let cfg = FpmEnvConfig::default();
        let hand = Arc::new(HandModel::from_urdf_file(&asset_path(&cfg.hand_urdf)).unwrap());
        let arm = Arc::new(ArmModel::from_urdf_file(&asset_path(&cfg.arm_urdf)).unwrap());
        let env = FpmEnv::new(cfg, hand.clone(), arm).unwrap();
        let cube = ObjectShape::Cuboid {
            half_extents: [0.03; 3],
        };
        let goal = |j: f32| FpmPose {
            position: [0.0, -0.05, 0.08],
            rotation: [0.0, 0.0, 0.0, 1.0],
            joints: [j; 18],
        };
        let (open, closed) = (
            goal_scene(&env, &cube, &goal(0.0)),
            goal_scene(&env, &cube, &goal(0.8)),
        );
        let entities = open["entities"].as_array().unwrap();
        assert_eq!(entities.len(), 1 + hand.bodies.len());
        let palm = hand.bodies[0].name.as_str();
        assert!(entities.iter().all(|e| e["frame_id"] == palm));
        assert_eq!(entities[0]["id"], "goal/object");
        assert_eq!(
            entities[0]["triangles"][0]["pose"]["position"]["z"],
            0.08f32 as f64
        );
        // The last body is a distal finger link: the goal's joints move it.
        let last = |s: &Value| s["entities"][hand.bodies.len()].to_string();
        assert_ne!(last(&open), last(&closed));
    }
}
