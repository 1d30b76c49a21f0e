//! A grasping task: an object and its initial (drop) rotation (UniDexGrasp++ sec. 3).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::Rotation;
use rapier3d::parry::shape::SharedShape;
use serde::{Deserialize, Serialize};

use crate::objects::{ObjectShape, ObjectSpec};

/// An object ready for the simulator: its collision shape and material.
#[derive(Clone)]
pub struct TaskObject {
    /// Instance name, e.g. `mug_0042`.
    pub name: String,
    /// Category name.
    pub category: String,
    /// Collision shape in the object frame (origin at the volume centroid).
    pub shape: SharedShape,
    /// Mass (kg).
    pub mass: f32,
    /// Friction coefficient.
    pub friction: f32,
    /// sha256 of the object's canonical description (for logs and caches).
    pub content_hash: [u8; 32],
    /// The serialisable shape description `shape` was built from.
    pub description: ObjectShape,
}

impl TaskObject {
    /// Builds a simulator object from a shape description and material.
    pub fn new(
        name: &str,
        category: &str,
        description: ObjectShape,
        mass: f32,
        friction: f32,
    ) -> crate::Result<Self> {
        let shape = description
            .to_shared_shape()
            .ok_or_else(|| crate::SimError::InvalidInput {
                what: format!("object '{name}' shape"),
                message: "degenerate shape (a convex hull needs 4 non-coplanar points)".into(),
            })?;
        if !(mass > 0.0 && mass.is_finite() && friction >= 0.0 && friction.is_finite()) {
            return Err(crate::SimError::InvalidInput {
                what: format!("object '{name}' material"),
                message: format!(
                    "expected mass > 0 kg and friction >= 0, got {mass} and {friction}"
                ),
            });
        }
        let mut h = sha2::Sha256::new();
        use sha2::Digest;
        h.update(serde_json::to_vec(&description).unwrap_or_default());
        h.update(mass.to_bits().to_le_bytes());
        h.update(friction.to_bits().to_le_bytes());
        Ok(TaskObject {
            name: name.into(),
            category: category.into(),
            shape,
            mass,
            friction,
            content_hash: h.finalize().into(),
            description,
        })
    }

    /// Builds the simulator object of a library entry (geometry built or loaded from `cache`).
    pub fn from_spec(spec: &ObjectSpec, cache: Option<&std::path::Path>) -> crate::Result<Self> {
        let g = spec.geometry(cache)?;
        Self::new(
            &spec.name,
            &spec.category_name,
            g.shape,
            spec.mass,
            spec.friction,
        )
    }
}

/// A task: which object, dropped with which rotation, and where the hand starts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// Index of the object in the task set's object list.
    pub object: usize,
    /// Initial rotation as a unit quaternion `[x, y, z, w]`.
    pub rotation: [f32; 4],
    /// Offset of the hand's start pose from `EnvConfig::hand_start` palm-down: a translation (m,
    /// world frame) and a rotation vector (rad, world frame, about the wrist). Zero by default;
    /// evaluation draws small ones ([`Task::with_start_jitter`]) so one task is many episodes.
    #[serde(default)]
    pub start_offset: [f32; 6],
}

impl Task {
    /// A task with the hand at its nominal start pose.
    pub fn new(object: usize, rotation: [f32; 4]) -> Self {
        Task {
            object,
            rotation,
            start_offset: [0.0; 6],
        }
    }

    /// This task with a random hand start offset: a translation of length uniform in
    /// `[0, max_shift]` (m) along a uniformly random direction, and a rotation of at most `max_angle` (rad) about a uniformly random axis,
    /// drawn from `rng`.
    #[must_use]
    pub fn with_start_jitter(self, max_shift: f32, max_angle: f32, rng: &mut ChaCha8Rng) -> Self {
        let unit = |rng: &mut ChaCha8Rng| loop {
            let v: [f32; 3] = std::array::from_fn(|_| 2.0 * rng.random::<f32>() - 1.0);
            let n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            if n2 > 1e-6 && n2 <= 1.0 {
                return v;
            }
        };
        let p = unit(rng);
        let axis = unit(rng);
        let axis_len = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        let (shift, angle) = (
            rng.random::<f32>() * max_shift,
            rng.random::<f32>() * max_angle,
        );
        let pn = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let mut start_offset = [0.0; 6];
        for k in 0..3 {
            start_offset[k] = p[k] / pn * shift;
            start_offset[3 + k] = axis[k] / axis_len * angle;
        }
        Task {
            start_offset,
            ..self
        }
    }

    /// The rotation as a quaternion.
    pub fn rotation(&self) -> Rotation {
        let [x, y, z, w] = self.rotation;
        Rotation::from_xyzw(x, y, z, w).normalize()
    }

    /// A uniformly random rotation (Shoemake's method) from a seeded stream.
    pub fn random(object: usize, rng: &mut ChaCha8Rng) -> Self {
        let (u1, u2, u3): (f32, f32, f32) = (rng.random(), rng.random(), rng.random());
        let tau = std::f32::consts::TAU;
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let q = [
            a * (tau * u2).sin(),
            a * (tau * u2).cos(),
            b * (tau * u3).sin(),
            b * (tau * u3).cos(),
        ];
        Task::new(object, q)
    }
}

/// Builds `n_rot` random drop rotations for each of `objects` objects, in object
/// order, from `seed` (one ChaCha8 stream per object, so adding objects does not
/// change the rotations of the others).
pub fn task_grid(objects: usize, n_rot: usize, seed: u64) -> Vec<Task> {
    let mut out = Vec::with_capacity(objects * n_rot);
    for o in 0..objects {
        let mut rng =
            ChaCha8Rng::seed_from_u64(seed ^ (o as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        for _ in 0..n_rot {
            out.push(Task::random(o, &mut rng));
        }
    }
    out
}

/// Lowest point of `shape` under `rotation` along z, relative to its origin (m).
pub fn lowest_z(shape: &SharedShape, rotation: Rotation) -> f32 {
    let aabb = shape.compute_aabb(&rapier3d::math::Pose::from_rotation(rotation));
    aabb.mins.z
}
