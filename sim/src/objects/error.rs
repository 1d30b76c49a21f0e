//! Error type of the object library.

use std::path::PathBuf;

/// Result alias used throughout [`crate::objects`].
pub type Result<T> = std::result::Result<T, ObjectError>;

/// Everything that can go wrong while generating or loading objects.
///
/// Variants that concern a file carry its `path` so that the message names it,
/// together with what was expected of it.
#[derive(Debug, thiserror::Error)]
pub enum ObjectError {
    /// The mesh file does not exist.
    #[error("mesh file {path:?} not found (expected an existing .obj or .stl file)")]
    MissingFile {
        /// The path that was asked for.
        path: PathBuf,
    },
    /// The file extension is not one the loader understands.
    #[error("mesh file {path:?} has unsupported extension {extension:?} (expected .obj or .stl)")]
    UnsupportedExtension {
        /// The offending file.
        path: PathBuf,
        /// The extension found (empty when there is none).
        extension: String,
    },
    /// Reading the file failed at the OS level.
    #[error("could not read mesh file {path:?}: {source}")]
    Io {
        /// The offending file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be parsed as the format its extension promises.
    #[error("could not parse mesh file {path:?} as {format}: {message}")]
    Parse {
        /// The offending file.
        path: PathBuf,
        /// The expected format ("OBJ" or "STL").
        format: &'static str,
        /// The parser's message.
        message: String,
    },
    /// The file parsed but contains no triangles.
    #[error("mesh file {path:?} contains no triangles (expected at least 4 triangles enclosing a volume)")]
    EmptyMesh {
        /// The offending file.
        path: PathBuf,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("mesh file {path:?} has a non-finite coordinate in vertex {vertex} (expected finite numbers)")]
    NonFiniteVertex {
        /// The offending file.
        path: PathBuf,
        /// Index of the first bad vertex, in the order the loader produced them.
        vertex: usize,
    },
    /// A triangle references a vertex that does not exist.
    #[error("mesh file {path:?}: triangle {triangle} references vertex {vertex} but there are only {vertex_count} vertices")]
    BadIndex {
        /// The offending file.
        path: PathBuf,
        /// Index of the bad triangle.
        triangle: usize,
        /// The out-of-range vertex index.
        vertex: u32,
        /// Number of vertices in the mesh.
        vertex_count: usize,
    },
    /// The mesh encloses (almost) no volume, so no centroid or mass can be defined.
    #[error("mesh file {path:?} is degenerate: enclosed volume {volume:e} m^3 (expected a closed mesh with positive volume)")]
    DegenerateMesh {
        /// The offending file.
        path: PathBuf,
        /// The signed volume that was computed, in m³ after scaling.
        volume: f64,
    },
    /// The scale factor given for a mesh is not a positive finite number.
    #[error("mesh file {path:?}: invalid scale {scale} (expected a positive finite factor)")]
    InvalidScale {
        /// The mesh the scale was meant for.
        path: PathBuf,
        /// The rejected scale.
        scale: f32,
    },
    /// Writing the decomposition cache failed.
    #[error("could not write decomposition cache file {path:?}: {source}")]
    CacheWrite {
        /// The cache file (or its directory).
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Convex decomposition or hull construction produced nothing usable.
    #[error("geometry construction failed for {what}: {message}")]
    Geometry {
        /// The object or file concerned.
        what: String,
        /// What went wrong.
        message: String,
    },
    /// The library configuration is inconsistent.
    #[error("invalid library configuration: {0}")]
    InvalidConfig(String),
}
