//! On-demand geometry: collision shape plus render/sample mesh for a spec.

use std::path::Path;

use parry3d::math::Vector;
use serde::{Deserialize, Serialize};

use super::decompose::{decompose_cached, DecompositionSource};
use super::error::{ObjectError, Result};
use super::hash::Canon;
use super::mesh::{box_mesh, lathe, torus, tube_xy, uv_surface, TriMeshData};
use super::params::ShapeParams;
use super::shape::{CompoundPart, ObjectShape};

/// Segments around the axis for revolved meshes.
const SEGS: usize = 32;

/// Geometry of one object, in the object frame: the origin is the volume
/// centroid of `mesh`, axes as in the construction frame of [`ShapeParams`].
/// Lengths in metres, volume in m³.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectGeometry {
    /// Collision shape (native primitive, convex hull or compound).
    pub shape: ObjectShape,
    /// Render / point-sampling mesh; watertight (closed, consistently oriented,
    /// possibly several touching components) for every procedural category.
    pub mesh: TriMeshData,
    /// Enclosed volume of `mesh` (m³).
    pub volume: f32,
    /// Volume centroid of `mesh` in the object frame (m); zero up to rounding.
    pub center_of_mass: [f32; 3],
    /// Half extents of the mesh AABB (m).
    pub aabb_half_extents: [f32; 3],
    /// Centre of the mesh AABB in the object frame (m); e.g. the object rests on
    /// a table at height `h` when its origin is at `h + aabb_half_extents[1] - aabb_center[1]`.
    pub aabb_center: [f32; 3],
    /// Whether the convex parts were computed, cached or analytic.
    pub decomposition: DecompositionSource,
}

impl ObjectGeometry {
    /// SHA-256 of a canonical encoding of shape, mesh, volume and centroid.
    pub fn content_hash(&self) -> [u8; 32] {
        let mut c = Canon::new("objlib/geometry/v1");
        self.shape.encode(&mut c);
        c.bytes(&self.mesh.to_le_bytes());
        c.f32(self.volume);
        c.f32s(&self.center_of_mass);
        c.f32s(&self.aabb_half_extents);
        c.f32s(&self.aabb_center);
        c.finish()
    }

    /// Re-centres `mesh` (and `shape`, given in the same construction frame) on the
    /// mesh volume centroid. If `decompose` is set, `shape` is ignored and replaced
    /// by a VHACD compound of the centred mesh (cached in `cache`).
    pub(crate) fn finalize(
        mut mesh: TriMeshData,
        shape: ObjectShape,
        decompose: bool,
        cache: Option<&Path>,
        what: &str,
    ) -> Result<ObjectGeometry> {
        let (vol, c) = mesh.volume_and_centroid();
        if vol.is_nan() || vol <= 0.0 {
            return Err(ObjectError::Geometry {
                what: what.to_string(),
                message: format!("mesh encloses no positive volume ({vol:e} m^3)"),
            });
        }
        // Sub-micrometre offsets are rounding noise of symmetric shapes: snap them
        // to zero so those primitives stay native (not one-part compounds).
        let shift = c.map(|v| if v.abs() < 1e-7 { 0.0 } else { -v as f32 });
        mesh.translate(shift);
        let (vol, c) = mesh.volume_and_centroid();
        let (shape, decomposition) = if decompose {
            let dec = decompose_cached(&mesh, cache, what)?;
            let parts = dec
                .hulls
                .into_iter()
                .map(|points| CompoundPart::new([0.0; 3], ObjectShape::ConvexHull { points }))
                .collect();
            (ObjectShape::Compound { parts }, dec.source)
        } else {
            (shape.translated(shift), DecompositionSource::Analytic)
        };
        let (lo, hi) = mesh.aabb();
        Ok(ObjectGeometry {
            shape,
            mesh,
            volume: vol as f32,
            center_of_mass: c.map(|v| v as f32),
            aabb_half_extents: [0, 1, 2].map(|k| 0.5 * (hi[k] - lo[k])),
            aabb_center: [0, 1, 2].map(|k| 0.5 * (hi[k] + lo[k])),
            decomposition,
        })
    }
}

/// Convex hull mesh and shape of a point set.
fn hull(points: &[[f32; 3]], what: &str) -> Result<(TriMeshData, ObjectShape)> {
    let pts: Vec<Vector> = points.iter().map(|p| Vector::from_array(*p)).collect();
    let (v, idx) =
        parry3d::transformation::try_convex_hull(&pts).map_err(|e| ObjectError::Geometry {
            what: what.to_string(),
            message: format!("convex hull failed: {e:?}"),
        })?;
    let vertices: Vec<[f32; 3]> = v.iter().map(|p| p.to_array()).collect();
    let mut mesh = TriMeshData {
        vertices: vertices.clone(),
        indices: idx,
    };
    mesh.orient_outward();
    Ok((mesh, ObjectShape::ConvexHull { points: vertices }))
}

fn cuboid_part(lo: [f32; 3], hi: [f32; 3]) -> (TriMeshData, CompoundPart) {
    let c = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let h = [0, 1, 2].map(|k| 0.5 * (hi[k] - lo[k]));
    (
        box_mesh(lo, hi),
        CompoundPart::new(c, ObjectShape::Cuboid { half_extents: h }),
    )
}

fn boxes(list: &[([f32; 3], [f32; 3])]) -> (TriMeshData, ObjectShape) {
    let mut mesh = TriMeshData::default();
    let mut parts = Vec::new();
    for &(lo, hi) in list {
        let (m, p) = cuboid_part(lo, hi);
        mesh.append(&m);
        parts.push(p);
    }
    (mesh, ObjectShape::Compound { parts })
}

fn cylinder_mesh(r: f32, y0: f32, y1: f32) -> TriMeshData {
    lathe(&[[0.0, y0], [r, y0], [r, y1], [0.0, y1]], SEGS)
}

/// Builds the geometry of procedural parameters. `cache` is used only for the
/// VHACD categories (mug, bowl, ring).
pub(crate) fn build_procedural(
    params: &ShapeParams,
    cache: Option<&Path>,
    what: &str,
) -> Result<ObjectGeometry> {
    use std::f32::consts::{FRAC_PI_2, PI};
    let spow = |v: f32, e: f32| v.signum() * v.abs().powf(e);
    let (mesh, shape, decompose) = match *params {
        ShapeParams::Box { half_extents: h } | ShapeParams::Plate { half_extents: h } => (
            box_mesh(h.map(|v| -v), h),
            ObjectShape::Cuboid { half_extents: h },
            false,
        ),
        ShapeParams::Cube { half_extent: h } => (
            box_mesh([-h; 3], [h; 3]),
            ObjectShape::Cuboid {
                half_extents: [h; 3],
            },
            false,
        ),
        ShapeParams::Cylinder {
            radius: r,
            half_height: h,
        }
        | ShapeParams::Stick {
            radius: r,
            half_height: h,
        } => (
            cylinder_mesh(r, -h, h),
            ObjectShape::Cylinder {
                half_height: h,
                radius: r,
            },
            false,
        ),
        ShapeParams::Sphere { radius: r } => (
            uv_surface(16, SEGS, |eta, om| {
                [
                    r * eta.cos() * om.cos(),
                    r * eta.sin(),
                    r * eta.cos() * om.sin(),
                ]
            }),
            ObjectShape::Ball { radius: r },
            false,
        ),
        ShapeParams::Capsule {
            radius: r,
            half_height: h,
        } => {
            let mut profile = Vec::new();
            for i in 0..=8 {
                let a = -FRAC_PI_2 + FRAC_PI_2 * i as f32 / 8.0;
                profile.push([r * a.cos(), -h + r * a.sin()]);
            }
            for i in 0..=8 {
                let a = FRAC_PI_2 * i as f32 / 8.0;
                profile.push([r * a.cos(), h + r * a.sin()]);
            }
            (
                lathe(&profile, SEGS),
                ObjectShape::Capsule {
                    half_height: h,
                    radius: r,
                },
                false,
            )
        }
        ShapeParams::Cone {
            radius: r,
            half_height: h,
        } => (
            lathe(&[[0.0, -h], [r, -h], [0.0, h]], SEGS),
            ObjectShape::Cone {
                half_height: h,
                radius: r,
            },
            false,
        ),
        ShapeParams::Ellipsoid { radii: a } => {
            let m = uv_surface(12, 24, |eta, om| {
                [
                    a[0] * eta.cos() * om.cos(),
                    a[1] * eta.sin(),
                    a[2] * eta.cos() * om.sin(),
                ]
            });
            let (mesh, shape) = hull(&m.vertices, what)?;
            (mesh, shape, false)
        }
        ShapeParams::Superquadric {
            half_extents: a,
            e1,
            e2,
        } => {
            let m = uv_surface(16, 32, |eta, om| {
                let ce = spow(eta.cos(), e1);
                [
                    a[0] * ce * spow(om.cos(), e2),
                    a[1] * spow(eta.sin(), e1),
                    a[2] * ce * spow(om.sin(), e2),
                ]
            });
            let (mesh, shape) = hull(&m.vertices, what)?;
            (mesh, shape, false)
        }
        ShapeParams::Mug {
            outer_radius: r,
            wall,
            handle_radius: rho,
            handle_thickness: tau,
            ..
        } => {
            let mut mesh = lathe(&params.profile().expect("mug profile"), SEGS);
            // Handle: short straight stubs buried half-way into the wall, joined by a
            // semicircular arc of radius `rho` centred on the outer wall at y = 0.
            let x_in = r - 0.5 * wall;
            let mut path = vec![[x_in, -rho, 0.0]];
            for i in 0..=16 {
                let a = -FRAC_PI_2 + PI * i as f32 / 16.0;
                path.push([r + rho * a.cos(), rho * a.sin(), 0.0]);
            }
            path.push([x_in, rho, 0.0]);
            mesh.append(&tube_xy(&path, tau, 12));
            (mesh, ObjectShape::Compound { parts: vec![] }, true)
        }
        ShapeParams::Bottle {
            body_radius: a,
            body_height: bh,
            shoulder_height: sh,
            neck_radius: b,
            neck_height: nh,
        } => {
            let mesh = lathe(&params.profile().expect("bottle profile"), SEGS);
            let shoulder = lathe(&[[0.0, bh], [a, bh], [b, bh + sh], [0.0, bh + sh]], SEGS);
            let (_, shoulder_hull) = hull(&shoulder.vertices, what)?;
            let parts = vec![
                CompoundPart::new(
                    [0.0, 0.5 * bh, 0.0],
                    ObjectShape::Cylinder {
                        half_height: 0.5 * bh,
                        radius: a,
                    },
                ),
                CompoundPart::new([0.0; 3], shoulder_hull),
                CompoundPart::new(
                    [0.0, bh + sh + 0.5 * nh, 0.0],
                    ObjectShape::Cylinder {
                        half_height: 0.5 * nh,
                        radius: b,
                    },
                ),
            ];
            (mesh, ObjectShape::Compound { parts }, false)
        }
        ShapeParams::Bowl { .. } => (
            lathe(&params.profile().expect("bowl profile"), 48),
            ObjectShape::Compound { parts: vec![] },
            true,
        ),
        ShapeParams::LShape {
            long_length: a,
            short_length: b,
            thickness: t,
            depth: d,
        } => {
            let (m, s) = boxes(&[([0.0, 0.0, 0.0], [a, t, d]), ([0.0, t, 0.0], [t, b, d])]);
            (m, s, false)
        }
        ShapeParams::TShape {
            bar_length: a,
            stem_length: b,
            thickness: t,
            depth: d,
        } => {
            let (m, s) = boxes(&[
                ([-0.5 * a, b, 0.0], [0.5 * a, b + t, d]),
                ([-0.5 * t, 0.0, 0.0], [0.5 * t, b, d]),
            ]);
            (m, s, false)
        }
        ShapeParams::UShape {
            width: w,
            height: h,
            thickness: t,
            depth: d,
        } => {
            let (m, s) = boxes(&[
                ([0.0, 0.0, 0.0], [w, t, d]),
                ([0.0, t, 0.0], [t, h, d]),
                ([w - t, t, 0.0], [w, h, d]),
            ]);
            (m, s, false)
        }
        ShapeParams::RandomConvex { ref points } => {
            let (mesh, shape) = hull(points, what)?;
            (mesh, shape, false)
        }
        ShapeParams::Ring {
            major_radius,
            minor_radius,
        } => (
            torus(major_radius, minor_radius, 48, 16),
            ObjectShape::Compound { parts: vec![] },
            true,
        ),
        ShapeParams::Pyramid {
            base_half_extents: b,
            height,
            apex_offset: o,
        } => {
            let pts = [
                [-b[0], 0.0, -b[1]],
                [b[0], 0.0, -b[1]],
                [b[0], 0.0, b[1]],
                [-b[0], 0.0, b[1]],
                [o[0], height, o[1]],
            ];
            let (mesh, shape) = hull(&pts, what)?;
            (mesh, shape, false)
        }
        ShapeParams::Wedge {
            length: l,
            height: h,
            depth: d,
        } => {
            let pts = [
                [0.0, 0.0, 0.0],
                [l, 0.0, 0.0],
                [0.0, h, 0.0],
                [0.0, 0.0, d],
                [l, 0.0, d],
                [0.0, h, d],
            ];
            let (mesh, shape) = hull(&pts, what)?;
            (mesh, shape, false)
        }
        ShapeParams::HexPrism {
            circumradius: r,
            half_height: h,
        } => {
            let m = lathe(&[[0.0, -h], [r, -h], [r, h], [0.0, h]], 6);
            let (mesh, shape) = hull(&m.vertices, what)?;
            (mesh, shape, false)
        }
        ShapeParams::Frustum { .. } => {
            let m = lathe(&params.profile().expect("frustum profile"), SEGS);
            let (mesh, shape) = hull(&m.vertices, what)?;
            (mesh, shape, false)
        }
        ShapeParams::Dumbbell {
            bar_radius: rb,
            bar_length: l,
            weight_radius: rw,
            weight_length: lw,
        } => {
            let mesh = lathe(&params.profile().expect("dumbbell profile"), SEGS);
            let yw = 0.5 * (l + lw);
            let parts = vec![
                CompoundPart::new(
                    [0.0, -yw, 0.0],
                    ObjectShape::Cylinder {
                        half_height: 0.5 * lw,
                        radius: rw,
                    },
                ),
                CompoundPart::new(
                    [0.0; 3],
                    ObjectShape::Cylinder {
                        half_height: 0.5 * l,
                        radius: rb,
                    },
                ),
                CompoundPart::new(
                    [0.0, yw, 0.0],
                    ObjectShape::Cylinder {
                        half_height: 0.5 * lw,
                        radius: rw,
                    },
                ),
            ];
            (mesh, ObjectShape::Compound { parts }, false)
        }
        ShapeParams::Hammer {
            handle_radius: r,
            handle_length: l,
            head_half_extents: h,
        } => {
            let mut mesh = cylinder_mesh(r, 0.0, l);
            let (head_mesh, head) = cuboid_part([-h[0], l, -h[2]], [h[0], l + 2.0 * h[1], h[2]]);
            mesh.append(&head_mesh);
            let parts = vec![
                CompoundPart::new(
                    [0.0, 0.5 * l, 0.0],
                    ObjectShape::Cylinder {
                        half_height: 0.5 * l,
                        radius: r,
                    },
                ),
                head,
            ];
            (mesh, ObjectShape::Compound { parts }, false)
        }
        ShapeParams::UserMesh { ref path, scale } => {
            return super::user_mesh::load_user_mesh_with_cache(Path::new(path), scale, cache);
        }
    };
    ObjectGeometry::finalize(mesh, shape, decompose, cache, what)
}
