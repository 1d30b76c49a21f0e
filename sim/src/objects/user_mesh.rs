//! Loading user meshes (.obj via tobj, .stl via stl_io).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use super::error::{ObjectError, Result};
use super::geometry::ObjectGeometry;
use super::mesh::TriMeshData;
use super::shape::ObjectShape;

/// Smallest volume (m³) a user mesh must enclose after scaling (1 mm³).
pub const MIN_USER_VOLUME: f64 = 1e-9;

/// Default decomposition cache directory for [`load_user_mesh`]: the
/// `OBJLIB_CACHE_DIR` environment variable if set, else `<temp>/objlib-vhacd-cache`.
pub fn default_cache_dir() -> PathBuf {
    std::env::var_os("OBJLIB_CACHE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("objlib-vhacd-cache"))
}

/// Loads a user mesh, scales it by `scale` (file units → m), centres it on its
/// volume centroid and decomposes it with VHACD, caching the hulls in
/// [`default_cache_dir`]. See [`load_user_mesh_with_cache`].
pub fn load_user_mesh(path: &Path, scale: f32) -> Result<ObjectGeometry> {
    let dir = default_cache_dir();
    load_user_mesh_with_cache(path, scale, Some(&dir))
}

/// Reads the raw triangle mesh of an .obj or .stl file (file units), validated:
/// non-empty, finite coordinates, in-range indices.
pub fn read_mesh_file(path: &Path) -> Result<TriMeshData> {
    if !path.is_file() {
        return Err(ObjectError::MissingFile {
            path: path.to_path_buf(),
        });
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let mesh = match ext.as_str() {
        "obj" => read_obj(path)?,
        "stl" => read_stl(path)?,
        _ => {
            return Err(ObjectError::UnsupportedExtension {
                path: path.to_path_buf(),
                extension: ext,
            })
        }
    };
    if mesh.indices.is_empty() {
        return Err(ObjectError::EmptyMesh {
            path: path.to_path_buf(),
        });
    }
    if let Some(vertex) = mesh
        .vertices
        .iter()
        .position(|v| v.iter().any(|x| !x.is_finite()))
    {
        return Err(ObjectError::NonFiniteVertex {
            path: path.to_path_buf(),
            vertex,
        });
    }
    for (triangle, t) in mesh.indices.iter().enumerate() {
        if let Some(&vertex) = t.iter().find(|&&i| i as usize >= mesh.vertices.len()) {
            return Err(ObjectError::BadIndex {
                path: path.to_path_buf(),
                triangle,
                vertex,
                vertex_count: mesh.vertices.len(),
            });
        }
    }
    Ok(mesh)
}

fn read_obj(path: &Path) -> Result<TriMeshData> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _materials) = tobj::load_obj(path, &opts).map_err(|e| ObjectError::Parse {
        path: path.to_path_buf(),
        format: "OBJ",
        message: e.to_string(),
    })?;
    let mut mesh = TriMeshData::default();
    for m in models {
        let base = mesh.vertices.len() as u32;
        mesh.vertices
            .extend(m.mesh.positions.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        mesh.indices.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|c| [c[0] + base, c[1] + base, c[2] + base]),
        );
    }
    Ok(mesh)
}

fn read_stl(path: &Path) -> Result<TriMeshData> {
    let file = File::open(path).map_err(|source| ObjectError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = BufReader::new(file);
    let stl = stl_io::read_stl(&mut reader).map_err(|e| ObjectError::Parse {
        path: path.to_path_buf(),
        format: "STL",
        message: e.to_string(),
    })?;
    Ok(TriMeshData {
        vertices: stl.vertices.iter().map(|v| v.0).collect(),
        indices: stl
            .faces
            .iter()
            .map(|f| f.vertices.map(|i| i as u32))
            .collect(),
    })
}

/// Like [`load_user_mesh`] with an explicit cache directory (`None`: no caching).
///
/// Inward-wound meshes are flipped. The mesh must enclose at least
/// [`MIN_USER_VOLUME`] after scaling, else [`ObjectError::DegenerateMesh`].
pub fn load_user_mesh_with_cache(
    path: &Path,
    scale: f32,
    cache: Option<&Path>,
) -> Result<ObjectGeometry> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(ObjectError::InvalidScale {
            path: path.to_path_buf(),
            scale,
        });
    }
    let mut mesh = read_mesh_file(path)?;
    for v in &mut mesh.vertices {
        for x in v.iter_mut() {
            *x *= scale;
        }
    }
    let (vol, _) = mesh.volume_and_centroid();
    if vol.abs() < MIN_USER_VOLUME || !vol.is_finite() {
        return Err(ObjectError::DegenerateMesh {
            path: path.to_path_buf(),
            volume: vol,
        });
    }
    if vol < 0.0 {
        mesh.flip_orientation();
    }
    let what = path.display().to_string();
    ObjectGeometry::finalize(
        mesh,
        ObjectShape::Compound { parts: vec![] },
        true,
        cache,
        &what,
    )
}
