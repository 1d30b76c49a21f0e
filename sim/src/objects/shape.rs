//! Collision shape description, convertible to a parry [`SharedShape`].

use parry3d::math::{Pose, Rot3, Vector};
use parry3d::shape::SharedShape;
use serde::{Deserialize, Serialize};

use super::hash::Canon;

/// One part of an [`ObjectShape::Compound`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompoundPart {
    /// Translation of the part frame in the object frame (m).
    pub translation: [f32; 3],
    /// Rotation of the part frame as a unit quaternion `[x, y, z, w]`.
    pub rotation: [f32; 4],
    /// The part shape (a primitive or a convex hull, never a nested compound).
    pub shape: ObjectShape,
}

/// Collision shape in the object frame (metres).
///
/// Axis convention (parry's): [`ObjectShape::Cylinder`], [`ObjectShape::Capsule`]
/// and [`ObjectShape::Cone`] are centred on their local origin with their axis
/// along local **Y**; a cone's apex is at `+half_height` and its base at
/// `-half_height`. Primitives are converted to parry's native shapes so contacts
/// use the fast analytic routines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ObjectShape {
    /// Box.
    Cuboid {
        /// Half extents along local X, Y, Z (m).
        half_extents: [f32; 3],
    },
    /// Sphere.
    Ball {
        /// Radius (m).
        radius: f32,
    },
    /// Cylinder along local Y.
    Cylinder {
        /// Half height (m).
        half_height: f32,
        /// Radius (m).
        radius: f32,
    },
    /// Capsule along local Y (segment from `-half_height` to `+half_height`).
    Capsule {
        /// Half length of the inner segment (m).
        half_height: f32,
        /// Radius (m).
        radius: f32,
    },
    /// Cone along local Y, apex at `+half_height`.
    Cone {
        /// Half height (m).
        half_height: f32,
        /// Base radius (m).
        radius: f32,
    },
    /// Convex hull of the points (m).
    ConvexHull {
        /// Hull points (m).
        points: Vec<[f32; 3]>,
    },
    /// Rigid union of parts.
    Compound {
        /// The parts.
        parts: Vec<CompoundPart>,
    },
}

/// The identity quaternion `[x, y, z, w]`.
pub const IDENTITY_ROTATION: [f32; 4] = [0.0, 0.0, 0.0, 1.0];

impl ObjectShape {
    /// Builds the parry shape. Fails if a convex hull is degenerate (flat or fewer than 4 points).
    pub fn to_shared_shape(&self) -> Option<SharedShape> {
        Some(match self {
            ObjectShape::Cuboid { half_extents: h } => SharedShape::cuboid(h[0], h[1], h[2]),
            ObjectShape::Ball { radius } => SharedShape::ball(*radius),
            ObjectShape::Cylinder {
                half_height,
                radius,
            } => SharedShape::cylinder(*half_height, *radius),
            ObjectShape::Capsule {
                half_height,
                radius,
            } => SharedShape::capsule_y(*half_height, *radius),
            ObjectShape::Cone {
                half_height,
                radius,
            } => SharedShape::cone(*half_height, *radius),
            ObjectShape::ConvexHull { points } => {
                let pts: Vec<Vector> = points.iter().map(|p| Vector::from_array(*p)).collect();
                SharedShape::convex_hull(&pts)?
            }
            ObjectShape::Compound { parts } => {
                let mut v = Vec::with_capacity(parts.len());
                for p in parts {
                    v.push((p.pose(), p.shape.to_shared_shape()?));
                }
                SharedShape::compound(v)
            }
        })
    }

    /// Number of leaf parts (1 for a non-compound shape).
    pub fn part_count(&self) -> usize {
        match self {
            ObjectShape::Compound { parts } => parts.len(),
            _ => 1,
        }
    }

    /// Axis-aligned bounds `(min, max)` in the object frame (m) of each leaf part.
    pub fn part_aabbs(&self) -> Option<Vec<([f32; 3], [f32; 3])>> {
        let leaves: Vec<(Pose, &ObjectShape)> = match self {
            ObjectShape::Compound { parts } => parts.iter().map(|p| (p.pose(), &p.shape)).collect(),
            s => vec![(Pose::IDENTITY, s)],
        };
        let mut out = Vec::with_capacity(leaves.len());
        for (pose, s) in leaves {
            let aabb = s.to_shared_shape()?.compute_aabb(&pose);
            out.push((aabb.mins.to_array(), aabb.maxs.to_array()));
        }
        Some(out)
    }

    /// Returns this shape moved by `t` (m) in its parent frame. Convex hulls
    /// move their points, compounds their parts; a primitive becomes a
    /// one-part compound unless `t` is zero.
    pub fn translated(self, t: [f32; 3]) -> ObjectShape {
        if t == [0.0; 3] {
            return self;
        }
        match self {
            ObjectShape::ConvexHull { points } => ObjectShape::ConvexHull {
                points: points
                    .into_iter()
                    .map(|p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]])
                    .collect(),
            },
            ObjectShape::Compound { parts } => ObjectShape::Compound {
                parts: parts
                    .into_iter()
                    .map(|p| CompoundPart {
                        translation: [
                            p.translation[0] + t[0],
                            p.translation[1] + t[1],
                            p.translation[2] + t[2],
                        ],
                        ..p
                    })
                    .collect(),
            },
            prim => ObjectShape::Compound {
                parts: vec![CompoundPart {
                    translation: t,
                    rotation: IDENTITY_ROTATION,
                    shape: prim,
                }],
            },
        }
    }

    /// Feeds a canonical encoding into `c`.
    pub(crate) fn encode(&self, c: &mut Canon) {
        match self {
            ObjectShape::Cuboid { half_extents } => {
                c.u8(0);
                c.f32s(half_extents);
            }
            ObjectShape::Ball { radius } => {
                c.u8(1);
                c.f32(*radius);
            }
            ObjectShape::Cylinder {
                half_height,
                radius,
            } => {
                c.u8(2);
                c.f32s(&[*half_height, *radius]);
            }
            ObjectShape::Capsule {
                half_height,
                radius,
            } => {
                c.u8(3);
                c.f32s(&[*half_height, *radius]);
            }
            ObjectShape::Cone {
                half_height,
                radius,
            } => {
                c.u8(4);
                c.f32s(&[*half_height, *radius]);
            }
            ObjectShape::ConvexHull { points } => {
                c.u8(5);
                c.u64(points.len() as u64);
                for p in points {
                    c.f32s(p);
                }
            }
            ObjectShape::Compound { parts } => {
                c.u8(6);
                c.u64(parts.len() as u64);
                for p in parts {
                    c.f32s(&p.translation);
                    c.f32s(&p.rotation);
                    p.shape.encode(c);
                }
            }
        }
    }
}

impl CompoundPart {
    /// A part with identity rotation.
    pub fn new(translation: [f32; 3], shape: ObjectShape) -> Self {
        CompoundPart {
            translation,
            rotation: IDENTITY_ROTATION,
            shape,
        }
    }

    /// The part pose as a parry [`Pose`].
    pub fn pose(&self) -> Pose {
        let [x, y, z, w] = self.rotation;
        Pose::from_parts(
            Vector::from_array(self.translation),
            Rot3::from_xyzw(x, y, z, w).normalize(),
        )
    }
}
