//! Procedural object categories.

use serde::{Deserialize, Serialize};

/// A procedural object category.
///
/// The discriminant order of [`Category::ALL`] is part of the seeding scheme
/// (see [`Category::index`]): never reorder existing variants, only append.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Rectangular box (native cuboid).
    Box,
    /// Cube (native cuboid with equal sides).
    Cube,
    /// Solid cylinder along local Y (native cylinder).
    Cylinder,
    /// Sphere (native ball).
    Sphere,
    /// Capsule along local Y (native capsule).
    Capsule,
    /// Solid cone along local Y, apex at +Y (native cone, offset so the centroid is the origin).
    Cone,
    /// Tri-axial ellipsoid (convex hull of a tessellation).
    Ellipsoid,
    /// Rounded-box superellipsoid (convex hull of a tessellation).
    Superquadric,
    /// Mug: open cylindrical shell with a bottom and a side handle (VHACD compound).
    /// The handle tube is buried half a wall thickness into the wall; that tiny
    /// overlap is counted twice in the mesh volume.
    Mug,
    /// Bottle: cylindrical body, conical shoulder and cylindrical neck (primitive compound).
    Bottle,
    /// Bowl: open revolved shell (VHACD compound).
    Bowl,
    /// L-shaped bracket made of two boxes (primitive compound).
    LShape,
    /// T-shaped piece made of two boxes (primitive compound).
    TShape,
    /// Convex hull of random points.
    RandomConvex,
    /// Torus-like ring lying in the XZ plane (VHACD compound).
    Ring,
    /// Rectangular pyramid with an offset apex (convex hull).
    Pyramid,
    /// Right-triangle wedge extruded along Z (convex hull).
    Wedge,
    /// Hexagonal prism along Y (convex hull).
    HexPrism,
    /// Flat rectangular plate (native cuboid, thin along Y).
    Plate,
    /// Long thin cylinder along Y (native cylinder).
    Stick,
    /// Dumbbell: a bar with a disc weight at each end, along Y (primitive compound of cylinders).
    Dumbbell,
    /// Hammer: cylindrical handle along Y with a box head on top (primitive compound).
    Hammer,
    /// Truncated cone along Y (convex hull).
    Frustum,
    /// U-shaped piece made of three boxes (primitive compound).
    UShape,
}

impl Category {
    /// Every procedural category, in stable index order.
    pub const ALL: [Category; 24] = [
        Category::Box,
        Category::Cube,
        Category::Cylinder,
        Category::Sphere,
        Category::Capsule,
        Category::Cone,
        Category::Ellipsoid,
        Category::Superquadric,
        Category::Mug,
        Category::Bottle,
        Category::Bowl,
        Category::LShape,
        Category::TShape,
        Category::RandomConvex,
        Category::Ring,
        Category::Pyramid,
        Category::Wedge,
        Category::HexPrism,
        Category::Plate,
        Category::Stick,
        Category::Dumbbell,
        Category::Hammer,
        Category::Frustum,
        Category::UShape,
    ];

    /// The categories held out as unseen by default (see [`crate::objects::LibraryConfig`]).
    pub const DEFAULT_UNSEEN: [Category; 4] = [
        Category::Wedge,
        Category::Ring,
        Category::Hammer,
        Category::UShape,
    ];

    /// Stable index of the category (its position in [`Category::ALL`]); used for seeding.
    pub fn index(self) -> usize {
        Category::ALL
            .iter()
            .position(|&c| c == self)
            .expect("every category is listed in ALL")
    }

    /// Stable snake_case name, used for object names such as `mug_0042`.
    pub fn name(self) -> &'static str {
        match self {
            Category::Box => "box",
            Category::Cube => "cube",
            Category::Cylinder => "cylinder",
            Category::Sphere => "sphere",
            Category::Capsule => "capsule",
            Category::Cone => "cone",
            Category::Ellipsoid => "ellipsoid",
            Category::Superquadric => "superquadric",
            Category::Mug => "mug",
            Category::Bottle => "bottle",
            Category::Bowl => "bowl",
            Category::LShape => "l_shape",
            Category::TShape => "t_shape",
            Category::RandomConvex => "random_convex",
            Category::Ring => "ring",
            Category::Pyramid => "pyramid",
            Category::Wedge => "wedge",
            Category::HexPrism => "hex_prism",
            Category::Plate => "plate",
            Category::Stick => "stick",
            Category::Dumbbell => "dumbbell",
            Category::Hammer => "hammer",
            Category::Frustum => "frustum",
            Category::UShape => "u_shape",
        }
    }

    /// Parses a name produced by [`Category::name`].
    pub fn from_name(name: &str) -> Option<Category> {
        Category::ALL.iter().copied().find(|c| c.name() == name)
    }

    /// Whether the collision shape of this category comes from VHACD (and hence the cache).
    pub fn uses_vhacd(self) -> bool {
        matches!(self, Category::Mug | Category::Bowl | Category::Ring)
    }
}
