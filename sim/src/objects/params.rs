//! Per-category shape parameters and their samplers.
//!
//! All lengths are in metres. Samplers are sized for a human-like hand: the
//! longest extent of every object lies in [`MIN_EXTENT`, `MAX_EXTENT`] and the
//! widths a hand closes around are mostly 3–10 cm.

use std::f32::consts::PI;

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::category::Category;
use super::hash::Canon;

/// Smallest allowed longest extent of a procedural object, in metres.
pub const MIN_EXTENT: f32 = 0.04;
/// Largest allowed longest extent of a procedural object, in metres.
pub const MAX_EXTENT: f32 = 0.20;

/// Shape parameters of one object, in metres (exponents are unitless).
///
/// Construction frame conventions (before re-centring on the volume centroid):
/// revolved shapes (cylinder, cone, capsule, mug, bottle, bowl, ring, frustum,
/// hex prism, dumbbell, stick) have their axis along local +Y, matching parry's
/// cylinder/capsule/cone convention.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ShapeParams {
    /// Box with the given half extents (m).
    Box {
        /// Half extents along X, Y, Z (m).
        half_extents: [f32; 3],
    },
    /// Cube with the given half side (m).
    Cube {
        /// Half side length (m).
        half_extent: f32,
    },
    /// Cylinder along Y.
    Cylinder {
        /// Radius (m).
        radius: f32,
        /// Half height along Y (m).
        half_height: f32,
    },
    /// Sphere.
    Sphere {
        /// Radius (m).
        radius: f32,
    },
    /// Capsule along Y; total length is `2 * (half_height + radius)`.
    Capsule {
        /// Radius (m).
        radius: f32,
        /// Half length of the cylindrical section (m).
        half_height: f32,
    },
    /// Cone along Y with apex at +Y.
    Cone {
        /// Base radius (m).
        radius: f32,
        /// Half height (m).
        half_height: f32,
    },
    /// Ellipsoid with semi-axes along X, Y, Z.
    Ellipsoid {
        /// Semi-axes (m).
        radii: [f32; 3],
    },
    /// Superellipsoid `|x/a|^(2/e2) ...` with latitude exponent `e1` (along Y) and longitude exponent `e2`.
    Superquadric {
        /// Half extents along X, Y, Z (m).
        half_extents: [f32; 3],
        /// Latitude exponent (unitless, in (0, 1] for a rounded box).
        e1: f32,
        /// Longitude exponent (unitless, in (0, 1]).
        e2: f32,
    },
    /// Mug along Y (opening at +Y) with a semicircular handle on the +X side.
    Mug {
        /// Outer radius of the cup (m).
        outer_radius: f32,
        /// Total height of the cup (m).
        height: f32,
        /// Wall thickness (m).
        wall: f32,
        /// Bottom thickness (m).
        bottom: f32,
        /// Radius of the handle's centre-line arc (m).
        handle_radius: f32,
        /// Radius of the handle tube (m).
        handle_thickness: f32,
    },
    /// Bottle along Y (neck at +Y).
    Bottle {
        /// Body radius (m).
        body_radius: f32,
        /// Body height (m).
        body_height: f32,
        /// Height of the conical shoulder (m).
        shoulder_height: f32,
        /// Neck radius (m).
        neck_radius: f32,
        /// Neck height (m).
        neck_height: f32,
    },
    /// Bowl along Y (opening at +Y).
    Bowl {
        /// Rim outer radius (m).
        outer_radius: f32,
        /// Total height (m).
        height: f32,
        /// Wall and bottom thickness (m).
        wall: f32,
        /// Radius of the flat outer base (m).
        base_radius: f32,
    },
    /// L bracket: a bar along X and a bar along Y sharing a corner, extruded along Z.
    LShape {
        /// Length of the X bar (m).
        long_length: f32,
        /// Total height of the Y bar including the shared corner (m).
        short_length: f32,
        /// Bar thickness (m).
        thickness: f32,
        /// Extrusion depth along Z (m).
        depth: f32,
    },
    /// T piece: a bar along X on top of a stem along Y, extruded along Z.
    TShape {
        /// Length of the top bar (m).
        bar_length: f32,
        /// Length of the stem below the bar (m).
        stem_length: f32,
        /// Bar and stem thickness (m).
        thickness: f32,
        /// Extrusion depth along Z (m).
        depth: f32,
    },
    /// Convex hull of the given points (m).
    RandomConvex {
        /// Hull input points (m).
        points: Vec<[f32; 3]>,
    },
    /// Torus lying in the XZ plane (axis Y).
    Ring {
        /// Distance from the axis to the tube centre (m).
        major_radius: f32,
        /// Tube radius (m).
        minor_radius: f32,
    },
    /// Pyramid with a rectangular base in the XZ plane and apex at +Y.
    Pyramid {
        /// Base half extents along X and Z (m).
        base_half_extents: [f32; 2],
        /// Height (m).
        height: f32,
        /// Apex offset from the base centre along X and Z (m), inside the base.
        apex_offset: [f32; 2],
    },
    /// Right-triangle wedge: legs along X and Y, extruded along Z.
    Wedge {
        /// Leg length along X (m).
        length: f32,
        /// Leg length along Y (m).
        height: f32,
        /// Extrusion depth along Z (m).
        depth: f32,
    },
    /// Regular hexagonal prism along Y, one vertex on +X.
    HexPrism {
        /// Circumradius of the hexagon (m).
        circumradius: f32,
        /// Half height (m).
        half_height: f32,
    },
    /// Thin plate (thin along Y).
    Plate {
        /// Half extents (m).
        half_extents: [f32; 3],
    },
    /// Long thin cylinder along Y.
    Stick {
        /// Radius (m).
        radius: f32,
        /// Half length (m).
        half_height: f32,
    },
    /// Dumbbell along Y: bar plus one disc weight at each end.
    Dumbbell {
        /// Bar radius (m).
        bar_radius: f32,
        /// Length of the bar between the weights (m).
        bar_length: f32,
        /// Weight radius (m).
        weight_radius: f32,
        /// Length of each weight along Y (m).
        weight_length: f32,
    },
    /// Hammer: handle along Y, box head on top elongated along X.
    Hammer {
        /// Handle radius (m).
        handle_radius: f32,
        /// Handle length (m).
        handle_length: f32,
        /// Half extents of the head (m).
        head_half_extents: [f32; 3],
    },
    /// Truncated cone along Y.
    Frustum {
        /// Radius at -Y (m).
        bottom_radius: f32,
        /// Radius at +Y (m).
        top_radius: f32,
        /// Half height (m).
        half_height: f32,
    },
    /// U piece: a base bar along X and two uprights, extruded along Z.
    UShape {
        /// Total width along X (m).
        width: f32,
        /// Total height along Y (m).
        height: f32,
        /// Bar thickness (m).
        thickness: f32,
        /// Extrusion depth along Z (m).
        depth: f32,
    },
    /// A user-supplied mesh file (.obj or .stl) scaled by `scale`.
    UserMesh {
        /// Path of the mesh file.
        path: String,
        /// Uniform scale applied to the file's coordinates (file units → m).
        scale: f32,
    },
}

fn u(rng: &mut impl Rng, lo: f32, hi: f32) -> f32 {
    rng.random_range(lo..hi)
}

impl ShapeParams {
    /// Samples parameters of `category` from `rng`.
    pub fn sample(category: Category, rng: &mut impl Rng) -> ShapeParams {
        use Category as C;
        match category {
            C::Box => ShapeParams::Box {
                half_extents: [
                    u(rng, 0.015, 0.045),
                    u(rng, 0.025, 0.09),
                    u(rng, 0.015, 0.045),
                ],
            },
            C::Cube => ShapeParams::Cube {
                half_extent: u(rng, 0.02, 0.045),
            },
            C::Cylinder => ShapeParams::Cylinder {
                radius: u(rng, 0.015, 0.045),
                half_height: u(rng, 0.02, 0.09),
            },
            C::Sphere => ShapeParams::Sphere {
                radius: u(rng, 0.02, 0.05),
            },
            C::Capsule => ShapeParams::Capsule {
                radius: u(rng, 0.015, 0.04),
                half_height: u(rng, 0.01, 0.06),
            },
            C::Cone => ShapeParams::Cone {
                radius: u(rng, 0.02, 0.05),
                half_height: u(rng, 0.025, 0.075),
            },
            C::Ellipsoid => ShapeParams::Ellipsoid {
                radii: [u(rng, 0.02, 0.06), u(rng, 0.02, 0.06), u(rng, 0.02, 0.06)],
            },
            C::Superquadric => ShapeParams::Superquadric {
                half_extents: [u(rng, 0.02, 0.05), u(rng, 0.02, 0.06), u(rng, 0.02, 0.05)],
                e1: u(rng, 0.25, 0.9),
                e2: u(rng, 0.25, 0.9),
            },
            C::Mug => {
                let outer_radius = u(rng, 0.03, 0.045);
                let height = u(rng, 0.07, 0.12);
                let handle_thickness = u(rng, 0.005, 0.008);
                let max_handle = (0.5 * height - handle_thickness - 0.008).min(0.032);
                ShapeParams::Mug {
                    outer_radius,
                    height,
                    wall: u(rng, 0.004, 0.007),
                    bottom: u(rng, 0.005, 0.01),
                    handle_radius: u(rng, 0.018, max_handle.max(0.0185)),
                    handle_thickness,
                }
            }
            C::Bottle => ShapeParams::Bottle {
                body_radius: u(rng, 0.025, 0.045),
                body_height: u(rng, 0.06, 0.12),
                shoulder_height: u(rng, 0.015, 0.03),
                neck_radius: u(rng, 0.01, 0.016),
                neck_height: u(rng, 0.015, 0.035),
            },
            C::Bowl => {
                let outer_radius = u(rng, 0.045, 0.08);
                ShapeParams::Bowl {
                    outer_radius,
                    height: u(rng, 0.03, 0.06),
                    wall: u(rng, 0.004, 0.007),
                    base_radius: u(rng, 0.4, 0.6) * outer_radius,
                }
            }
            C::LShape => ShapeParams::LShape {
                long_length: u(rng, 0.06, 0.18),
                short_length: u(rng, 0.05, 0.15),
                thickness: u(rng, 0.015, 0.03),
                depth: u(rng, 0.02, 0.05),
            },
            C::TShape => ShapeParams::TShape {
                bar_length: u(rng, 0.06, 0.18),
                stem_length: u(rng, 0.04, 0.15),
                thickness: u(rng, 0.015, 0.03),
                depth: u(rng, 0.02, 0.05),
            },
            C::RandomConvex => {
                let n = rng.random_range(10..=24);
                let axes = [u(rng, 0.03, 0.10), u(rng, 0.03, 0.10), u(rng, 0.03, 0.10)];
                let mut pts: Vec<[f32; 3]> = (0..n)
                    .map(|_| {
                        // Random direction (rejection-free via normalised box sample) and
                        // radius in [0.7, 1] so the hull is well filled.
                        let mut d = [0.0f32; 3];
                        loop {
                            for v in d.iter_mut() {
                                *v = u(rng, -1.0, 1.0);
                            }
                            let l2 = d.iter().map(|v| v * v).sum::<f32>();
                            if l2 > 1e-4 && l2 <= 1.0 {
                                let s = u(rng, 0.7, 1.0) / l2.sqrt();
                                break [d[0] * s * axes[0], d[1] * s * axes[1], d[2] * s * axes[2]];
                            }
                        }
                    })
                    .collect();
                // Rescale so the longest AABB extent is exactly a sampled target.
                let target = u(rng, 0.05, 0.15);
                let ext = points_extents(&pts);
                let longest = ext[0].max(ext[1]).max(ext[2]);
                let s = target / longest;
                for p in pts.iter_mut() {
                    for v in p.iter_mut() {
                        *v *= s;
                    }
                }
                ShapeParams::RandomConvex { points: pts }
            }
            C::Ring => {
                let minor_radius = u(rng, 0.008, 0.015);
                ShapeParams::Ring {
                    major_radius: u(rng, 0.025, 0.065).max(2.0 * minor_radius),
                    minor_radius,
                }
            }
            C::Pyramid => {
                let bx = u(rng, 0.02, 0.05);
                let bz = u(rng, 0.02, 0.05);
                ShapeParams::Pyramid {
                    base_half_extents: [bx, bz],
                    height: u(rng, 0.04, 0.12),
                    apex_offset: [u(rng, -0.5, 0.5) * bx, u(rng, -0.5, 0.5) * bz],
                }
            }
            C::Wedge => ShapeParams::Wedge {
                length: u(rng, 0.05, 0.15),
                height: u(rng, 0.03, 0.10),
                depth: u(rng, 0.03, 0.08),
            },
            C::HexPrism => ShapeParams::HexPrism {
                circumradius: u(rng, 0.02, 0.045),
                half_height: u(rng, 0.015, 0.075),
            },
            C::Plate => ShapeParams::Plate {
                half_extents: [
                    u(rng, 0.04, 0.09),
                    u(rng, 0.003, 0.0075),
                    u(rng, 0.025, 0.06),
                ],
            },
            C::Stick => ShapeParams::Stick {
                radius: u(rng, 0.006, 0.012),
                half_height: u(rng, 0.06, 0.10),
            },
            C::Dumbbell => ShapeParams::Dumbbell {
                bar_radius: u(rng, 0.007, 0.012),
                bar_length: u(rng, 0.05, 0.10),
                weight_radius: u(rng, 0.018, 0.03),
                weight_length: u(rng, 0.015, 0.03),
            },
            C::Hammer => ShapeParams::Hammer {
                handle_radius: u(rng, 0.01, 0.016),
                handle_length: u(rng, 0.09, 0.16),
                head_half_extents: [
                    u(rng, 0.03, 0.06),
                    u(rng, 0.012, 0.02),
                    u(rng, 0.017, 0.025),
                ],
            },
            C::Frustum => ShapeParams::Frustum {
                bottom_radius: u(rng, 0.02, 0.045),
                top_radius: u(rng, 0.01, 0.045),
                half_height: u(rng, 0.02, 0.07),
            },
            C::UShape => {
                let width = u(rng, 0.07, 0.15);
                ShapeParams::UShape {
                    width,
                    height: u(rng, 0.05, 0.12),
                    thickness: u(rng, 0.012, 0.025).min(0.25 * width),
                    depth: u(rng, 0.02, 0.05),
                }
            }
        }
    }

    /// The procedural category these parameters belong to (`None` for user meshes).
    pub fn category(&self) -> Option<Category> {
        use Category as C;
        Some(match self {
            ShapeParams::Box { .. } => C::Box,
            ShapeParams::Cube { .. } => C::Cube,
            ShapeParams::Cylinder { .. } => C::Cylinder,
            ShapeParams::Sphere { .. } => C::Sphere,
            ShapeParams::Capsule { .. } => C::Capsule,
            ShapeParams::Cone { .. } => C::Cone,
            ShapeParams::Ellipsoid { .. } => C::Ellipsoid,
            ShapeParams::Superquadric { .. } => C::Superquadric,
            ShapeParams::Mug { .. } => C::Mug,
            ShapeParams::Bottle { .. } => C::Bottle,
            ShapeParams::Bowl { .. } => C::Bowl,
            ShapeParams::LShape { .. } => C::LShape,
            ShapeParams::TShape { .. } => C::TShape,
            ShapeParams::RandomConvex { .. } => C::RandomConvex,
            ShapeParams::Ring { .. } => C::Ring,
            ShapeParams::Pyramid { .. } => C::Pyramid,
            ShapeParams::Wedge { .. } => C::Wedge,
            ShapeParams::HexPrism { .. } => C::HexPrism,
            ShapeParams::Plate { .. } => C::Plate,
            ShapeParams::Stick { .. } => C::Stick,
            ShapeParams::Dumbbell { .. } => C::Dumbbell,
            ShapeParams::Hammer { .. } => C::Hammer,
            ShapeParams::Frustum { .. } => C::Frustum,
            ShapeParams::UShape { .. } => C::UShape,
            ShapeParams::UserMesh { .. } => return None,
        })
    }

    /// Full axis-aligned extents (size along X, Y, Z) in metres, computed from the
    /// parameters alone. `None` for user meshes (unknown without loading the file).
    pub fn extents(&self) -> Option<[f32; 3]> {
        Some(match *self {
            ShapeParams::Box { half_extents: h } | ShapeParams::Plate { half_extents: h } => {
                [2.0 * h[0], 2.0 * h[1], 2.0 * h[2]]
            }
            ShapeParams::Superquadric {
                half_extents: h, ..
            } => [2.0 * h[0], 2.0 * h[1], 2.0 * h[2]],
            ShapeParams::Cube { half_extent: h } => [2.0 * h; 3],
            ShapeParams::Cylinder {
                radius: r,
                half_height: h,
            }
            | ShapeParams::Cone {
                radius: r,
                half_height: h,
            }
            | ShapeParams::Stick {
                radius: r,
                half_height: h,
            } => [2.0 * r, 2.0 * h, 2.0 * r],
            ShapeParams::Sphere { radius: r } => [2.0 * r; 3],
            ShapeParams::Capsule {
                radius: r,
                half_height: h,
            } => [2.0 * r, 2.0 * (h + r), 2.0 * r],
            ShapeParams::Ellipsoid { radii: r } => [2.0 * r[0], 2.0 * r[1], 2.0 * r[2]],
            ShapeParams::Mug {
                outer_radius: r,
                height,
                handle_radius,
                handle_thickness,
                ..
            } => [2.0 * r + handle_radius + handle_thickness, height, 2.0 * r],
            ShapeParams::Bottle {
                body_radius,
                body_height,
                shoulder_height,
                neck_height,
                ..
            } => [
                2.0 * body_radius,
                body_height + shoulder_height + neck_height,
                2.0 * body_radius,
            ],
            ShapeParams::Bowl {
                outer_radius: r,
                height,
                ..
            } => [2.0 * r, height, 2.0 * r],
            ShapeParams::LShape {
                long_length,
                short_length,
                depth,
                ..
            } => [long_length, short_length, depth],
            ShapeParams::TShape {
                bar_length,
                stem_length,
                thickness,
                depth,
            } => [bar_length, stem_length + thickness, depth],
            ShapeParams::RandomConvex { ref points } => points_extents(points),
            ShapeParams::Ring {
                major_radius: a,
                minor_radius: b,
            } => [2.0 * (a + b), 2.0 * b, 2.0 * (a + b)],
            ShapeParams::Pyramid {
                base_half_extents: b,
                height,
                ..
            } => [2.0 * b[0], height, 2.0 * b[1]],
            ShapeParams::Wedge {
                length,
                height,
                depth,
            } => [length, height, depth],
            ShapeParams::HexPrism {
                circumradius: r,
                half_height: h,
            } => [2.0 * r, 2.0 * h, 3.0f32.sqrt() * r],
            ShapeParams::Dumbbell {
                bar_radius,
                bar_length,
                weight_radius,
                weight_length,
            } => {
                let d = 2.0 * weight_radius.max(bar_radius);
                [d, bar_length + 2.0 * weight_length, d]
            }
            ShapeParams::Hammer {
                handle_radius,
                handle_length,
                head_half_extents: h,
            } => [
                (2.0 * h[0]).max(2.0 * handle_radius),
                handle_length + 2.0 * h[1],
                (2.0 * h[2]).max(2.0 * handle_radius),
            ],
            ShapeParams::Frustum {
                bottom_radius,
                top_radius,
                half_height,
            } => {
                let d = 2.0 * bottom_radius.max(top_radius);
                [d, 2.0 * half_height, d]
            }
            ShapeParams::UShape {
                width,
                height,
                depth,
                ..
            } => [width, height, depth],
            ShapeParams::UserMesh { .. } => return None,
        })
    }

    /// Volume in m³ estimated from the parameters alone (no meshing).
    ///
    /// Exact for primitives, boxes-made compounds and revolved solids (Pappus);
    /// for the mug the small handle/wall overlap is ignored; for
    /// [`ShapeParams::RandomConvex`] it is a fixed fraction (0.3) of the AABB
    /// volume. `None` for user meshes. Used only to derive the spec mass.
    pub fn approx_volume(&self) -> Option<f32> {
        Some(match *self {
            ShapeParams::Box { half_extents: h } | ShapeParams::Plate { half_extents: h } => {
                8.0 * h[0] * h[1] * h[2]
            }
            ShapeParams::Cube { half_extent: h } => 8.0 * h * h * h,
            ShapeParams::Cylinder {
                radius: r,
                half_height: h,
            }
            | ShapeParams::Stick {
                radius: r,
                half_height: h,
            } => PI * r * r * 2.0 * h,
            ShapeParams::Sphere { radius: r } => 4.0 / 3.0 * PI * r * r * r,
            ShapeParams::Capsule {
                radius: r,
                half_height: h,
            } => PI * r * r * 2.0 * h + 4.0 / 3.0 * PI * r * r * r,
            ShapeParams::Cone {
                radius: r,
                half_height: h,
            } => PI * r * r * 2.0 * h / 3.0,
            ShapeParams::Ellipsoid { radii: r } => 4.0 / 3.0 * PI * r[0] * r[1] * r[2],
            ShapeParams::Superquadric {
                half_extents: h,
                e1,
                e2,
            } => {
                let beta = |a: f64, b: f64| (ln_gamma(a) + ln_gamma(b) - ln_gamma(a + b)).exp();
                let (e1, e2) = (e1 as f64, e2 as f64);
                (2.0 * (h[0] * h[1] * h[2]) as f64
                    * e1
                    * e2
                    * beta(e1 / 2.0 + 1.0, e1)
                    * beta(e2 / 2.0, e2 / 2.0)) as f32
            }
            ShapeParams::Mug {
                outer_radius: r,
                height,
                wall,
                bottom,
                handle_radius,
                handle_thickness,
            } => {
                let ri = r - wall;
                PI * (r * r - ri * ri) * (height - bottom)
                    + PI * r * r * bottom
                    + PI * handle_thickness * handle_thickness * (PI * handle_radius + wall)
            }
            ShapeParams::Bottle {
                body_radius: a,
                body_height,
                shoulder_height,
                neck_radius: b,
                neck_height,
            } => {
                PI * a * a * body_height
                    + PI * shoulder_height / 3.0 * (a * a + a * b + b * b)
                    + PI * b * b * neck_height
            }
            ShapeParams::Bowl { .. }
            | ShapeParams::Dumbbell { .. }
            | ShapeParams::Frustum { .. } => {
                pappus_volume(&self.profile().expect("revolved shape has a profile"))
            }
            ShapeParams::LShape {
                long_length,
                short_length,
                thickness: t,
                depth,
            } => (long_length * t + t * (short_length - t)) * depth,
            ShapeParams::TShape {
                bar_length,
                stem_length,
                thickness: t,
                depth,
            } => (bar_length * t + t * stem_length) * depth,
            ShapeParams::RandomConvex { ref points } => {
                let e = points_extents(points);
                0.3 * e[0] * e[1] * e[2]
            }
            ShapeParams::Ring {
                major_radius: a,
                minor_radius: b,
            } => 2.0 * PI * PI * a * b * b,
            ShapeParams::Pyramid {
                base_half_extents: b,
                height,
                ..
            } => 4.0 * b[0] * b[1] * height / 3.0,
            ShapeParams::Wedge {
                length,
                height,
                depth,
            } => 0.5 * length * height * depth,
            ShapeParams::HexPrism {
                circumradius: r,
                half_height: h,
            } => 1.5 * 3.0f32.sqrt() * r * r * 2.0 * h,
            ShapeParams::Hammer {
                handle_radius: r,
                handle_length,
                head_half_extents: h,
            } => PI * r * r * handle_length + 8.0 * h[0] * h[1] * h[2],
            ShapeParams::UShape {
                width,
                height,
                thickness: t,
                depth,
            } => (width * t + 2.0 * t * (height - t)) * depth,
            ShapeParams::UserMesh { .. } => return None,
        })
    }

    /// Closed (r, y) profile polygon for solids of revolution about Y that are
    /// meshed by revolving it (bowl, dumbbell, frustum, bottle, ...).
    /// Points with `r == 0` lie on the axis.
    pub(crate) fn profile(&self) -> Option<Vec<[f32; 2]>> {
        Some(match *self {
            ShapeParams::Bowl {
                outer_radius: r,
                height: h,
                wall: w,
                base_radius: rb,
            } => {
                const N: usize = 10;
                let mut p = vec![[0.0, 0.0]];
                // Outer surface: flat base up to a quarter-ellipse reaching the rim.
                for i in 0..=N {
                    let t = i as f32 / N as f32 * std::f32::consts::FRAC_PI_2;
                    p.push([rb + (r - rb) * t.sin(), h * (1.0 - t.cos())]);
                }
                // Inner surface, offset inward by the wall thickness, walked back down.
                let (rbi, ri) = ((rb - w).max(0.5 * rb), r - w);
                for i in (0..=N).rev() {
                    let t = i as f32 / N as f32 * std::f32::consts::FRAC_PI_2;
                    p.push([rbi + (ri - rbi) * t.sin(), w + (h - w) * (1.0 - t.cos())]);
                }
                p.push([0.0, w]);
                p
            }
            ShapeParams::Dumbbell {
                bar_radius: rb,
                bar_length: l,
                weight_radius: rw,
                weight_length: lw,
            } => {
                let y0 = -0.5 * l - lw;
                vec![
                    [0.0, y0],
                    [rw, y0],
                    [rw, -0.5 * l],
                    [rb, -0.5 * l],
                    [rb, 0.5 * l],
                    [rw, 0.5 * l],
                    [rw, -y0],
                    [0.0, -y0],
                ]
            }
            ShapeParams::Frustum {
                bottom_radius: a,
                top_radius: b,
                half_height: h,
            } => {
                vec![[0.0, -h], [a, -h], [b, h], [0.0, h]]
            }
            ShapeParams::Bottle {
                body_radius: a,
                body_height: bh,
                shoulder_height: sh,
                neck_radius: b,
                neck_height: nh,
            } => {
                vec![
                    [0.0, 0.0],
                    [a, 0.0],
                    [a, bh],
                    [b, bh + sh],
                    [b, bh + sh + nh],
                    [0.0, bh + sh + nh],
                ]
            }
            ShapeParams::Mug {
                outer_radius: r,
                height: h,
                wall: w,
                bottom: b,
                ..
            } => vec![
                [0.0, -0.5 * h],
                [r, -0.5 * h],
                [r, 0.5 * h],
                [r - w, 0.5 * h],
                [r - w, -0.5 * h + b],
                [0.0, -0.5 * h + b],
            ],
            _ => return None,
        })
    }

    /// Feeds a canonical encoding of the parameters into `c`.
    pub(crate) fn encode(&self, c: &mut Canon) {
        let (tag, vals): (&str, Vec<f32>) = match self {
            ShapeParams::Box { half_extents } => ("box", half_extents.to_vec()),
            ShapeParams::Cube { half_extent } => ("cube", vec![*half_extent]),
            ShapeParams::Cylinder {
                radius,
                half_height,
            } => ("cylinder", vec![*radius, *half_height]),
            ShapeParams::Sphere { radius } => ("sphere", vec![*radius]),
            ShapeParams::Capsule {
                radius,
                half_height,
            } => ("capsule", vec![*radius, *half_height]),
            ShapeParams::Cone {
                radius,
                half_height,
            } => ("cone", vec![*radius, *half_height]),
            ShapeParams::Ellipsoid { radii } => ("ellipsoid", radii.to_vec()),
            ShapeParams::Superquadric {
                half_extents,
                e1,
                e2,
            } => (
                "superquadric",
                vec![half_extents[0], half_extents[1], half_extents[2], *e1, *e2],
            ),
            ShapeParams::Mug {
                outer_radius,
                height,
                wall,
                bottom,
                handle_radius,
                handle_thickness,
            } => (
                "mug",
                vec![
                    *outer_radius,
                    *height,
                    *wall,
                    *bottom,
                    *handle_radius,
                    *handle_thickness,
                ],
            ),
            ShapeParams::Bottle {
                body_radius,
                body_height,
                shoulder_height,
                neck_radius,
                neck_height,
            } => (
                "bottle",
                vec![
                    *body_radius,
                    *body_height,
                    *shoulder_height,
                    *neck_radius,
                    *neck_height,
                ],
            ),
            ShapeParams::Bowl {
                outer_radius,
                height,
                wall,
                base_radius,
            } => ("bowl", vec![*outer_radius, *height, *wall, *base_radius]),
            ShapeParams::LShape {
                long_length,
                short_length,
                thickness,
                depth,
            } => (
                "l_shape",
                vec![*long_length, *short_length, *thickness, *depth],
            ),
            ShapeParams::TShape {
                bar_length,
                stem_length,
                thickness,
                depth,
            } => (
                "t_shape",
                vec![*bar_length, *stem_length, *thickness, *depth],
            ),
            ShapeParams::RandomConvex { points } => {
                ("random_convex", points.iter().flatten().copied().collect())
            }
            ShapeParams::Ring {
                major_radius,
                minor_radius,
            } => ("ring", vec![*major_radius, *minor_radius]),
            ShapeParams::Pyramid {
                base_half_extents,
                height,
                apex_offset,
            } => (
                "pyramid",
                vec![
                    base_half_extents[0],
                    base_half_extents[1],
                    *height,
                    apex_offset[0],
                    apex_offset[1],
                ],
            ),
            ShapeParams::Wedge {
                length,
                height,
                depth,
            } => ("wedge", vec![*length, *height, *depth]),
            ShapeParams::HexPrism {
                circumradius,
                half_height,
            } => ("hex_prism", vec![*circumradius, *half_height]),
            ShapeParams::Plate { half_extents } => ("plate", half_extents.to_vec()),
            ShapeParams::Stick {
                radius,
                half_height,
            } => ("stick", vec![*radius, *half_height]),
            ShapeParams::Dumbbell {
                bar_radius,
                bar_length,
                weight_radius,
                weight_length,
            } => (
                "dumbbell",
                vec![*bar_radius, *bar_length, *weight_radius, *weight_length],
            ),
            ShapeParams::Hammer {
                handle_radius,
                handle_length,
                head_half_extents,
            } => (
                "hammer",
                vec![
                    *handle_radius,
                    *handle_length,
                    head_half_extents[0],
                    head_half_extents[1],
                    head_half_extents[2],
                ],
            ),
            ShapeParams::Frustum {
                bottom_radius,
                top_radius,
                half_height,
            } => ("frustum", vec![*bottom_radius, *top_radius, *half_height]),
            ShapeParams::UShape {
                width,
                height,
                thickness,
                depth,
            } => ("u_shape", vec![*width, *height, *thickness, *depth]),
            ShapeParams::UserMesh { path, scale } => {
                c.str("user_mesh");
                c.str(path);
                c.f32(*scale);
                return;
            }
        };
        c.str(tag);
        c.f32s(&vals);
    }
}

/// Full AABB extents of a point set (m).
pub(crate) fn points_extents(points: &[[f32; 3]]) -> [f32; 3] {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]
}

/// Volume of the solid obtained by revolving a closed (r, y) polygon about Y
/// (second theorem of Pappus, evaluated edge by edge).
pub(crate) fn pappus_volume(profile: &[[f32; 2]]) -> f32 {
    // V = 2π ∮ r * (area element) = π ∑ (r_i^2 + r_i r_j + r_j^2)(y_j - y_i) / 3 up to sign.
    let n = profile.len();
    let mut v = 0.0f64;
    for i in 0..n {
        let [r0, y0] = profile[i];
        let [r1, y1] = profile[(i + 1) % n];
        let (r0, y0, r1, y1) = (r0 as f64, y0 as f64, r1 as f64, y1 as f64);
        v += (r0 * r0 + r0 * r1 + r1 * r1) * (y1 - y0);
    }
    (std::f64::consts::PI * v.abs() / 3.0) as f32
}

/// Natural log of the gamma function (Lanczos approximation, |err| < 1e-10 for x > 0).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_known_values() {
        assert!((ln_gamma(1.0)).abs() < 1e-12);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-10);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-10);
    }

    #[test]
    fn superquadric_volume_limits() {
        let v = |e: f32| {
            ShapeParams::Superquadric {
                half_extents: [0.01, 0.02, 0.03],
                e1: e,
                e2: e,
            }
            .approx_volume()
            .unwrap()
        };
        let ellipsoid = 4.0 / 3.0 * PI * 0.01 * 0.02 * 0.03;
        assert!((v(1.0) - ellipsoid).abs() < 1e-6 * ellipsoid.max(1e-12) + 1e-12);
        let boxv = 8.0 * 0.01 * 0.02 * 0.03;
        assert!((v(0.02) - boxv).abs() / boxv < 0.02);
    }

    #[test]
    fn pappus_of_cylinder_and_sign_independence() {
        let p = [[0.0, 0.0], [0.02, 0.0], [0.02, 0.1], [0.0, 0.1]];
        let want = PI * 0.02 * 0.02 * 0.1;
        assert!((pappus_volume(&p) - want).abs() < 1e-9);
        let mut r = p;
        r.reverse();
        assert!((pappus_volume(&r) - want).abs() < 1e-9);
    }
}
