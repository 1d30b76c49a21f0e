//! The functional parts of the procedural objects: the surface regions on which UniDexFPM's goal
//! grasps are synthesised (paper sec. III-A: a goal is a grasp "on a functional part", e.g. a mug
//! by its handle, a bottle by its neck).
//!
//! The procedural generator knows where each part is from the object's shape parameters, so a
//! part is a box of the object frame (the frame of [`ObjectGeometry`]: origin at the volume
//! centroid, axes of the construction frame) selecting the surface points that belong to it. A
//! category without distinct parts (boxes, spheres, user meshes...) has one part, the whole surface.

use rand::Rng;

use crate::objects::{ObjectGeometry, ShapeParams, TriMeshData};

/// Margin (m) between two parts that share a boundary, so a grasp on one is not on the other.
const PART_GAP: f32 = 0.002;

/// Where a part lies on the object's surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Region {
    /// The whole surface.
    Whole,
    /// Surface points inside this box of the object frame (`lo ≤ p ≤ hi` per axis, m).
    Aabb {
        /// Lower corner (m).
        lo: [f32; 3],
        /// Upper corner (m).
        hi: [f32; 3],
    },
}

impl Region {
    /// Whether the object-frame point `p` (m) lies in the region.
    pub fn contains(&self, p: [f32; 3]) -> bool {
        match self {
            Region::Whole => true,
            Region::Aabb { lo, hi } => (0..3).all(|k| lo[k] <= p[k] && p[k] <= hi[k]),
        }
    }
}

/// One functional part of an object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FunctionalPart {
    /// Part name, e.g. `handle`, `neck`, `body`, `surface`.
    pub name: &'static str,
    /// Its surface region.
    pub region: Region,
}

/// The functional parts of an object with shape `params` and geometry `g` (`g` built from
/// `params`). Mugs: `handle` and `body`; bottles: `neck` and `body`; hammers: `handle` and
/// `head`; dumbbells: `bar`; every other category (and user meshes): `surface`.
pub fn functional_parts(params: &ShapeParams, g: &ObjectGeometry) -> Vec<FunctionalPart> {
    let (c, h) = (g.aabb_center, g.aabb_half_extents);
    let lo = [c[0] - h[0], c[1] - h[1], c[2] - h[2]];
    let hi = [c[0] + h[0], c[1] + h[1], c[2] + h[2]];
    // The object's AABB cut along axis `k` to [from, to].
    let slab = |k: usize, from: f32, to: f32| {
        let (mut l, mut u) = (lo, hi);
        l[k] = from;
        u[k] = to;
        Region::Aabb { lo: l, hi: u }
    };
    let part = |name, region| FunctionalPart { name, region };
    match *params {
        // The handle sticks out along +x beyond the cup's outer wall (radius r about the y axis).
        ShapeParams::Mug {
            handle_radius,
            handle_thickness,
            ..
        } => {
            let wall_x = hi[0] - handle_radius - handle_thickness;
            vec![
                part("handle", slab(0, wall_x + PART_GAP, hi[0])),
                part("body", slab(0, lo[0], wall_x - PART_GAP)),
            ]
        }
        // Body, then shoulder, then neck, along +y.
        ShapeParams::Bottle {
            body_height,
            neck_height,
            ..
        } => vec![
            part("neck", slab(1, hi[1] - neck_height + PART_GAP, hi[1])),
            part("body", slab(1, lo[1], lo[1] + body_height - PART_GAP)),
        ],
        // Handle along +y with the head on top.
        ShapeParams::Hammer {
            head_half_extents, ..
        } => {
            let head_y = hi[1] - 2.0 * head_half_extents[1];
            vec![
                part("handle", slab(1, lo[1], head_y - PART_GAP)),
                part("head", slab(1, head_y + PART_GAP, hi[1])),
            ]
        }
        // The bar between the two weights, centred on the origin along y.
        ShapeParams::Dumbbell { bar_length, .. } => vec![part(
            "bar",
            slab(
                1,
                c[1] - 0.5 * bar_length + PART_GAP,
                c[1] + 0.5 * bar_length - PART_GAP,
            ),
        )],
        _ => vec![part("surface", Region::Whole)],
    }
}

/// Draws surface points of one part: uniform by area over the mesh, kept when in the region.
pub struct PartSurface<'a> {
    mesh: &'a TriMeshData,
    region: Region,
    cdf: Vec<f64>,
}

impl<'a> PartSurface<'a> {
    /// The sampler of `region` on `mesh` (outward winding, as every procedural mesh has).
    pub fn new(mesh: &'a TriMeshData, region: Region) -> Self {
        let mut acc = 0.0f64;
        let cdf = mesh
            .indices
            .iter()
            .map(|t| {
                acc += f64::from(norm(triangle_cross(mesh, t))) * 0.5;
                acc
            })
            .collect();
        PartSurface { mesh, region, cdf }
    }

    /// A surface point (m, object frame) and its outward unit normal, drawn uniformly by area
    /// among the points in the region (rejection sampling, at most `tries` draws); `None` if none
    /// was found.
    pub fn sample(&self, tries: usize, rng: &mut impl Rng) -> Option<([f32; 3], [f32; 3])> {
        let total = *self.cdf.last()?;
        if total <= 0.0 {
            return None;
        }
        for _ in 0..tries {
            let x = rng.random::<f64>() * total;
            let i = self
                .cdf
                .partition_point(|&v| v <= x)
                .min(self.cdf.len() - 1);
            let t = self.mesh.indices[i];
            let [a, b, c] = t.map(|k| self.mesh.vertices[k as usize]);
            let r1 = rng.random::<f32>().sqrt();
            let r2 = rng.random::<f32>();
            let (wa, wb, wc) = (1.0 - r1, r1 * (1.0 - r2), r1 * r2);
            let p: [f32; 3] = std::array::from_fn(|k| wa * a[k] + wb * b[k] + wc * c[k]);
            let n = triangle_cross(self.mesh, &t);
            let len = norm(n);
            if len > 0.0 && self.region.contains(p) {
                return Some((p, n.map(|v| v / len)));
            }
        }
        None
    }
}

fn triangle_cross(mesh: &TriMeshData, t: &[u32; 3]) -> [f32; 3] {
    let [a, b, c] = t.map(|k| mesh.vertices[k as usize]);
    let u: [f32; 3] = std::array::from_fn(|k| b[k] - a[k]);
    let v: [f32; 3] = std::array::from_fn(|k| c[k] - a[k]);
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::{Category, LibraryConfig, ObjectLibrary};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn first(cat: Category) -> (ShapeParams, ObjectGeometry) {
        let lib = ObjectLibrary::generate(&LibraryConfig::default()).unwrap();
        let spec = lib.specs.iter().find(|s| s.category == Some(cat)).unwrap();
        (spec.params.clone(), spec.geometry(None).unwrap())
    }

    #[test]
    fn a_mug_handle_point_lies_beyond_the_cup_wall_and_faces_outward() {
        let (params, g) = first(Category::Mug);
        let parts = functional_parts(&params, &g);
        assert_eq!(
            parts.iter().map(|p| p.name).collect::<Vec<_>>(),
            ["handle", "body"]
        );
        let ShapeParams::Mug { outer_radius, .. } = params else {
            unreachable!()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..50 {
            let (p, n) = PartSurface::new(&g.mesh, parts[0].region)
                .sample(10_000, &mut rng)
                .unwrap();
            // The cup axis is y through the cup's centre; the handle is outside its radius.
            let axis_x = g.aabb_center[0] - g.aabb_half_extents[0] + outer_radius;
            assert!(p[0] - axis_x > outer_radius, "{p:?}");
            assert!((norm(n) - 1.0).abs() < 1e-4);
        }
    }

    #[test]
    fn the_normals_of_a_box_point_away_from_its_centre() {
        let (params, g) = first(Category::Box);
        let parts = functional_parts(&params, &g);
        assert_eq!(parts[0].region, Region::Whole);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..100 {
            let (p, n) = PartSurface::new(&g.mesh, parts[0].region)
                .sample(1, &mut rng)
                .unwrap();
            assert!(p[0] * n[0] + p[1] * n[1] + p[2] * n[2] > 0.0, "{p:?} {n:?}");
        }
    }

    #[test]
    fn a_region_the_surface_misses_gives_no_point() {
        let (_, g) = first(Category::Sphere);
        let far = Region::Aabb {
            lo: [1.0; 3],
            hi: [2.0; 3],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        assert!(PartSurface::new(&g.mesh, far)
            .sample(100, &mut rng)
            .is_none());
    }
}
