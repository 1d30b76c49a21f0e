//! Procedural object library for dexterous grasping.
//!
//! * [`ObjectLibrary::generate`] turns a [`LibraryConfig`] into thousands of cheap
//!   [`ObjectSpec`]s (category, parameters, mass, friction, split), deterministically
//!   from a seed.
//! * [`ObjectSpec::geometry`] builds an [`ObjectGeometry`] on demand: a collision
//!   [`ObjectShape`] (native parry primitives where possible, primitive compounds
//!   for L/T/U shapes, dumbbells, hammers and bottles, VHACD compounds cached on
//!   disk for mugs, bowls, rings and user meshes) and a watertight [`TriMeshData`].
//! * [`load_user_mesh`] loads .obj/.stl files.
//!
//! Units: metres, kilograms, m³. Object frame: origin at the volume centroid of
//! the mesh. Axis convention (parry's): cylinders, capsules and cones lie along
//! local Y; all revolved categories have their axis along Y, openings (mug,
//! bowl) and necks (bottle) towards +Y.

mod category;
mod decompose;
mod error;
mod geometry;
mod hash;
mod library;
mod mesh;
mod params;
mod shape;
mod user_mesh;

pub use category::Category;
pub use decompose::{
    cache_file, cache_key, decompose_cached, run_vhacd, vhacd_parameters, Decomposition,
    DecompositionSource, CACHE_FORMAT_VERSION,
};
pub use error::{ObjectError, Result};
pub use geometry::ObjectGeometry;
pub use hash::to_hex;
pub use library::{
    splitmix64, stream_seed, LibraryConfig, ObjectLibrary, ObjectSpec, Split, UserMesh,
    DENSITY_RANGE, FRICTION_RANGE, MAX_MASS, MIN_MASS,
};
pub use mesh::{sample_surface, TriMeshData};
pub use params::{ShapeParams, MAX_EXTENT, MIN_EXTENT};
pub use shape::{CompoundPart, ObjectShape, IDENTITY_ROTATION};
pub use user_mesh::{
    default_cache_dir, load_user_mesh, load_user_mesh_with_cache, parse_mesh_bytes, read_mesh_file,
    MeshFormat, MIN_USER_VOLUME,
};
