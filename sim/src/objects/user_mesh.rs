//! Loading user meshes (.obj via tobj, .stl via stl_io).

use std::io::Cursor;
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

/// The mesh file formats [`parse_mesh_bytes`] reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (text; faces triangulated, materials ignored).
    Obj,
    /// STL, binary or ASCII.
    Stl,
}

impl MeshFormat {
    /// The format a file name's extension names (case-insensitive `.obj` / `.stl`).
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        match ext.as_str() {
            "obj" => Ok(Self::Obj),
            "stl" => Ok(Self::Stl),
            _ => Err(ObjectError::UnsupportedExtension {
                path: path.to_path_buf(),
                extension: ext,
            }),
        }
    }
}

/// Reads the raw triangle mesh of an .obj or .stl file (file units), validated:
/// non-empty, finite coordinates, in-range indices.
pub fn read_mesh_file(path: &Path) -> Result<TriMeshData> {
    if !path.is_file() {
        return Err(ObjectError::MissingFile {
            path: path.to_path_buf(),
        });
    }
    let format = MeshFormat::from_path(path)?;
    let bytes = std::fs::read(path).map_err(|source| ObjectError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_mesh_bytes(&bytes, format, path)
}

/// Parses mesh file bytes of `format` (file units) and validates them as [`read_mesh_file`]
/// does; `path` only names the file in errors. Any input gives a mesh or an error, never a panic
/// (fuzzed: `docs/reliability.md`).
pub fn parse_mesh_bytes(bytes: &[u8], format: MeshFormat, path: &Path) -> Result<TriMeshData> {
    let mesh = match format {
        MeshFormat::Obj => parse_obj(bytes, path)?,
        MeshFormat::Stl => parse_stl(bytes, path)?,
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

fn parse_obj(bytes: &[u8], path: &Path) -> Result<TriMeshData> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    // Materials are not used, so `mtllib` lines never open other files.
    let no_materials = |_: &Path| Err(tobj::LoadError::OpenFileFailed);
    let text = without_texcoords_and_normals(bytes);
    let (models, _materials) = tobj::load_obj_buf(&mut Cursor::new(text), &opts, no_materials)
        .map_err(|e| ObjectError::Parse {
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

/// The OBJ bytes with every texture-coordinate (`vt`) and normal (`vn`) line blanked (line numbers
/// kept). The mesh uses neither, and tobj 4.0.5 overflows `vt * 2` / `vn * 3` on huge face indices
/// (found by fuzzing, `docs/reliability.md`); with no such lines it never reads those indices.
/// Lines are split and tokenised as tobj does (`\n`, Unicode whitespace); a line that is not UTF-8
/// is kept, for tobj to refuse.
fn without_texcoords_and_normals(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len());
    for line in bytes.split_inclusive(|&b| b == b'\n') {
        let first = std::str::from_utf8(line)
            .ok()
            .and_then(|l| l.split_whitespace().next());
        if matches!(first, Some("vt" | "vn")) {
            if line.ends_with(b"\n") {
                out.push(b'\n');
            }
        } else {
            out.extend_from_slice(line);
        }
    }
    out
}

fn parse_stl(bytes: &[u8], path: &Path) -> Result<TriMeshData> {
    let stl = stl_io::read_stl(&mut Cursor::new(bytes)).map_err(|e| ObjectError::Parse {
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

#[cfg(test)]
mod tests {
    use super::*;

    const QUAD: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf 1 2 5\n";

    #[test]
    fn texcoords_and_normals_are_dropped_before_tobj_and_the_mesh_is_unchanged() {
        let path = Path::new("quad.obj");
        let ours = parse_mesh_bytes(QUAD.as_bytes(), MeshFormat::Obj, path).unwrap();
        // tobj on the untouched text gives the same positions and triangles.
        let opts = tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ..Default::default()
        };
        let (models, _) = tobj::load_obj_buf(&mut Cursor::new(QUAD), &opts, |_| {
            Err(tobj::LoadError::OpenFileFailed)
        })
        .unwrap();
        let positions: Vec<[f32; 3]> = models[0]
            .mesh
            .positions
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        assert_eq!(ours.vertices, positions);
        let indices: Vec<u32> = ours.indices.iter().flatten().copied().collect();
        assert_eq!(indices, models[0].mesh.indices);
        assert_eq!(ours.indices.len(), 3);
        // Line numbers are kept: only the two lines are blanked.
        let blanked = without_texcoords_and_normals(QUAD.as_bytes());
        assert_eq!(
            blanked.iter().filter(|&&b| b == b'\n').count(),
            QUAD.lines().count()
        );
    }

    #[test]
    fn a_huge_texcoord_index_is_not_an_overflow() {
        // tobj 4.0.5 computes `vt * 2 + 1` unchecked; this index overflowed it (fuzzing).
        let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/9223372036854775807 2/1 3/1\n";
        let mesh = parse_mesh_bytes(obj.as_bytes(), MeshFormat::Obj, Path::new("big.obj"));
        assert!(mesh.is_ok(), "{mesh:?}");
    }
}
