//! User meshes: OBJ and STL loading, centring, caching, library entries and errors.

use std::fs;
use std::path::{Path, PathBuf};

use unidex_sim::objects::*;

/// Writes an OBJ of the L-shaped (non-convex) prism: an L in XY (units: cm) extruded 2 cm along Z.
fn write_l_obj(dir: &Path) -> PathBuf {
    // L outline (counter-clockwise): (0,0) (6,0) (6,2) (2,2) (2,5) (0,5).
    let outline = [
        [0.0, 0.0],
        [6.0, 0.0],
        [6.0, 2.0],
        [2.0, 2.0],
        [2.0, 5.0],
        [0.0, 5.0],
    ];
    let mut s = String::from("# test L prism\no L\n");
    for z in [0.0, 2.0] {
        for [x, y] in outline {
            s += &format!("v {x} {y} {z}\n");
        }
    }
    // Bottom (z=0, facing -Z) and top (z=2, facing +Z) as quads split by tobj.
    s += "f 1 6 5 4\nf 1 4 3 2\n";
    s += "f 7 8 9 10\nf 7 10 11 12\n";
    // Side walls.
    for i in 0..6 {
        let j = (i + 1) % 6;
        s += &format!("f {} {} {} {}\n", i + 1, j + 1, j + 7, i + 7);
    }
    let p = dir.join("l_prism.obj");
    fs::write(&p, s).unwrap();
    p
}

/// Writes a binary STL of an axis-aligned box with the given size (file units: mm), offset from the origin.
fn write_box_stl(dir: &Path, size: [f32; 3], offset: [f32; 3]) -> PathBuf {
    let c = |i: usize| -> [f32; 3] {
        [
            offset[0] + if i & 1 == 0 { 0.0 } else { size[0] },
            offset[1] + if i & 2 == 0 { 0.0 } else { size[1] },
            offset[2] + if i & 4 == 0 { 0.0 } else { size[2] },
        ]
    };
    let quads = [
        [0, 4, 6, 2],
        [1, 3, 7, 5],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 2, 3, 1],
        [4, 5, 7, 6],
    ];
    let mut tris = Vec::new();
    for q in quads {
        for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
            tris.push(stl_io::Triangle {
                normal: stl_io::Normal::new([0.0, 0.0, 0.0]),
                vertices: t.map(|i| stl_io::Vertex::new(c(i))),
            });
        }
    }
    let p = dir.join("box.stl");
    let mut f = fs::File::create(&p).unwrap();
    stl_io::write_stl(&mut f, tris.iter()).unwrap();
    p
}

#[test]
fn obj_loads_centred_decomposed_and_cached() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let path = write_l_obj(dir.path());
    let g = load_user_mesh_with_cache(&path, 0.01, Some(&cache)).unwrap();
    // Area of the L = 6*2 + 2*3 = 18 cm², times 2 cm depth = 36 cm³.
    assert!((g.volume - 36e-6).abs() < 1e-9, "volume {}", g.volume);
    let (_, c) = g.mesh.volume_and_centroid();
    assert!(c.iter().all(|v| v.abs() < 1e-6), "centroid {c:?}");
    assert!(g.mesh.is_watertight());
    let ext = g.aabb_half_extents.map(|h| 2.0 * h);
    for (got, want) in ext.iter().zip([0.06, 0.05, 0.02]) {
        assert!((got - want).abs() < 1e-6, "{ext:?}");
    }
    assert_eq!(g.decomposition, DecompositionSource::Computed);
    assert!(
        g.shape.part_count() >= 2,
        "a non-convex L needs several hulls"
    );
    assert!(g.shape.to_shared_shape().is_some());
    let again = load_user_mesh_with_cache(&path, 0.01, Some(&cache)).unwrap();
    assert_eq!(again.decomposition, DecompositionSource::CacheHit);
    assert_eq!(again.shape, g.shape);
    // A different scale is a different mesh, hence a different cache entry.
    let big = load_user_mesh_with_cache(&path, 0.02, Some(&cache)).unwrap();
    assert_eq!(big.decomposition, DecompositionSource::Computed);
}

#[test]
fn default_cache_loader_works() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_box_stl(dir.path(), [30.0, 40.0, 50.0], [3.0, 4.0, 5.0]);
    let g = load_user_mesh(&path, 0.001).unwrap();
    assert!((g.volume - 6e-5).abs() < 1e-9);
}

#[test]
fn stl_loads_and_is_recentred() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let path = write_box_stl(dir.path(), [30.0, 40.0, 50.0], [100.0, 200.0, -50.0]);
    let g = load_user_mesh_with_cache(&path, 0.001, Some(&cache)).unwrap();
    assert!((g.volume - 6e-5).abs() < 1e-9, "volume {}", g.volume);
    assert!(g.center_of_mass.iter().all(|v| v.abs() < 1e-6));
    let h = g.aabb_half_extents;
    assert!(
        (h[0] - 0.015).abs() < 1e-6 && (h[1] - 0.02).abs() < 1e-6 && (h[2] - 0.025).abs() < 1e-6
    );
    assert!(g.aabb_center.iter().all(|v| v.abs() < 1e-6));
    let (lo, hi) = g.mesh.aabb();
    for (plo, phi) in g.shape.part_aabbs().unwrap() {
        for k in 0..3 {
            assert!(plo[k] >= lo[k] - 1e-5 && phi[k] <= hi[k] + 1e-5);
        }
    }
}

#[test]
fn user_meshes_are_appended_to_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let obj = write_l_obj(dir.path());
    let stl = write_box_stl(dir.path(), [30.0, 40.0, 50.0], [0.0; 3]);
    let entry = |path: &Path, name: &str, split| UserMesh {
        path: path.to_path_buf(),
        category_name: name.into(),
        scale: if name == "bracket" { 0.01 } else { 0.001 },
        mass: 0.2,
        friction: 0.9,
        split,
    };
    let cfg = LibraryConfig {
        instances_per_category: 5,
        user_meshes: vec![
            entry(&obj, "bracket", Split::Train),
            entry(&stl, "brick", Split::TestUnseenCategory),
            entry(&stl, "bracket", Split::TestSeenCategory),
        ],
        ..LibraryConfig::default()
    };
    let lib = ObjectLibrary::generate(&cfg).unwrap();
    assert_eq!(lib.len(), Category::ALL.len() * 5 + 3);
    let names: Vec<&str> = lib.specs[lib.len() - 3..]
        .iter()
        .map(|s| s.name.as_str())
        .collect();
    assert_eq!(names, ["bracket_0000", "brick_0000", "bracket_0001"]);
    let s = lib.get("brick_0000").unwrap();
    assert_eq!(
        (s.category, s.mass, s.friction, s.split),
        (None, 0.2, 0.9, Split::TestUnseenCategory)
    );
    let cache = dir.path().join("cache");
    let g = s.geometry(Some(&cache)).unwrap();
    assert!((g.volume - 6e-5).abs() < 1e-9);
    assert_ne!(
        lib.get("bracket_0000").unwrap().content_hash(),
        lib.get("bracket_0001").unwrap().content_hash()
    );
    // A user category may not reuse a procedural name.
    let bad = LibraryConfig {
        user_meshes: vec![entry(&stl, "mug", Split::Train)],
        ..LibraryConfig::default()
    };
    assert!(matches!(
        ObjectLibrary::generate(&bad),
        Err(ObjectError::InvalidConfig(_))
    ));
}

fn err_of(path: &Path) -> ObjectError {
    load_user_mesh_with_cache(path, 1.0, None).unwrap_err()
}

fn assert_names_file(e: &ObjectError, path: &Path, expected: &str) {
    let msg = e.to_string();
    let file = path.file_name().unwrap().to_str().unwrap();
    assert!(msg.contains(file), "{msg:?} does not name {file}");
    assert!(msg.contains(expected), "{msg:?} does not say {expected:?}");
}

#[test]
fn bad_mesh_files_give_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();

    let missing = d.join("nope.obj");
    let e = err_of(&missing);
    assert!(
        matches!(&e, ObjectError::MissingFile { path } if path == &missing),
        "{e:?}"
    );
    assert_names_file(&e, &missing, "expected an existing");

    let ply = d.join("mesh.ply");
    fs::write(&ply, "ply\n").unwrap();
    let e = err_of(&ply);
    assert!(
        matches!(&e, ObjectError::UnsupportedExtension { extension, .. } if extension == "ply"),
        "{e:?}"
    );
    assert_names_file(&e, &ply, "expected .obj or .stl");

    let empty = d.join("empty.obj");
    fs::write(&empty, "# nothing here\n").unwrap();
    let e = err_of(&empty);
    assert!(
        matches!(&e, ObjectError::EmptyMesh { path } if path == &empty),
        "{e:?}"
    );
    assert_names_file(&e, &empty, "no triangles");

    let nan = d.join("nan.obj");
    fs::write(
        &nan,
        "v 0 0 0\nv 1 0 0\nv 0 NaN 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n",
    )
    .unwrap();
    let e = err_of(&nan);
    assert!(
        matches!(&e, ObjectError::NonFiniteVertex { path, .. } if path == &nan),
        "{e:?}"
    );
    assert_names_file(&e, &nan, "expected finite");

    let flat = d.join("flat.obj");
    fs::write(
        &flat,
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n",
    )
    .unwrap();
    let e = err_of(&flat);
    assert!(
        matches!(&e, ObjectError::DegenerateMesh { path, .. } if path == &flat),
        "{e:?}"
    );
    assert_names_file(&e, &flat, "positive volume");

    let garbage = d.join("garbage.stl");
    fs::write(&garbage, [7u8; 10]).unwrap();
    let e = err_of(&garbage);
    assert!(
        matches!(&e, ObjectError::Parse { format: "STL", .. }),
        "{e:?}"
    );
    assert_names_file(&e, &garbage, "STL");

    let bad_index = d.join("bad_index.obj");
    fs::write(&bad_index, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
    let e = err_of(&bad_index);
    assert!(
        matches!(e, ObjectError::Parse { .. } | ObjectError::BadIndex { .. }),
        "{e:?}"
    );
    assert_names_file(&e, &bad_index, "bad_index");

    let stl = write_box_stl(d, [1.0; 3], [0.0; 3]);
    let e = load_user_mesh_with_cache(&stl, -1.0, None).unwrap_err();
    assert!(matches!(e, ObjectError::InvalidScale { .. }));
    assert_names_file(&e, &stl, "positive finite");
}
