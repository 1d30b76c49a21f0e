//! Geometry on demand: frame, sizes, compound parts, parry conversion, VHACD cache.

use std::collections::BTreeMap;
use std::fs;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unidex_sim::objects::*;

/// Deterministic sample: instances 0, 17, 34, ... of every category (216 objects).
fn sample_specs() -> Vec<ObjectSpec> {
    let lib = ObjectLibrary::generate(&LibraryConfig::default()).unwrap();
    lib.specs
        .into_iter()
        .filter(|s| s.instance % 17 == 0)
        .collect()
}

fn len3(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn sampled_geometry_is_centred_sized_and_consistent() {
    let specs = sample_specs();
    assert!(specs.len() >= 200, "{} sampled", specs.len());
    let cache = tempfile::tempdir().unwrap();
    let mut times: BTreeMap<&str, (f64, usize, usize)> = BTreeMap::new();
    for s in &specs {
        let t = Instant::now();
        let g = s.geometry(Some(cache.path())).unwrap();
        let dt = t.elapsed().as_secs_f64();
        let e = times.entry(s.category_name.as_str()).or_default();
        e.0 += dt;
        e.1 += 1;
        e.2 = e.2.max(g.shape.part_count());

        // Frame: volume centroid at the origin (recomputed from the mesh).
        let (vol, c) = g.mesh.volume_and_centroid();
        let c = c.map(|v| v as f32);
        assert!(len3(c) < 1e-4, "{}: centroid {c:?}", s.name);
        assert!(len3(g.center_of_mass) < 1e-4, "{}", s.name);
        assert!((vol as f32 - g.volume).abs() <= 1e-6 * g.volume.max(1e-9) + 1e-12);

        // Watertight render mesh.
        assert!(g.mesh.is_watertight(), "{}: mesh not watertight", s.name);

        // Size: mesh AABB matches the parameter extents and the hand-size range.
        let ext = g.aabb_half_extents.map(|h| 2.0 * h);
        let pe = s.params.extents().unwrap();
        for k in 0..3 {
            assert!(
                (ext[k] - pe[k]).abs() <= 1e-3 + 0.02 * pe[k],
                "{}: axis {k} mesh {} vs params {}",
                s.name,
                ext[k],
                pe[k]
            );
        }
        let longest = ext[0].max(ext[1]).max(ext[2]);
        assert!(
            (MIN_EXTENT - 1e-3..=MAX_EXTENT + 1e-3).contains(&longest),
            "{}",
            s.name
        );

        // The parameter volume estimate (used for mass) agrees with the mesh.
        let approx = s.params.approx_volume().unwrap();
        let ratio = approx / g.volume;
        let tol = if s.category == Some(Category::RandomConvex) {
            0.6
        } else {
            0.06
        };
        assert!(
            (ratio - 1.0).abs() < tol,
            "{}: approx volume ratio {ratio}",
            s.name
        );

        // Compound / hull parts stay inside the mesh AABB (VHACD hulls use mesh vertices).
        let (lo, hi) = g.mesh.aabb();
        for (plo, phi) in g.shape.part_aabbs().expect("parry accepts every part") {
            for k in 0..3 {
                assert!(
                    plo[k] >= lo[k] - 1e-4 && phi[k] <= hi[k] + 1e-4,
                    "{}: part {plo:?}..{phi:?} outside {lo:?}..{hi:?}",
                    s.name
                );
            }
        }

        // The parry shape's own mass properties agree with the mesh.
        let shape = g.shape.to_shared_shape().expect("valid parry shape");
        let mp = shape.mass_properties(1.0);
        let com = mp.local_com.to_array();
        let vol_rel = (mp.mass() - g.volume) / g.volume;
        if g.decomposition == DecompositionSource::Analytic {
            assert!(len3(com) < 1e-3, "{}: parry com {com:?}", s.name);
            assert!(
                vol_rel.abs() < 0.03,
                "{}: parry volume rel err {vol_rel}",
                s.name
            );
        } else {
            // VHACD hulls approximate the shape; they may overlap and bridge gaps.
            assert!(len3(com) < 0.01, "{}: parry com {com:?}", s.name);
            assert!(
                vol_rel > -0.25 && vol_rel < 0.35,
                "{}: parry volume rel err {vol_rel}",
                s.name
            );
            assert!(s.category.unwrap().uses_vhacd());
        }

        // Primitive categories use native parry shapes.
        match s.category.unwrap() {
            Category::Box | Category::Cube | Category::Plate => {
                assert!(matches!(g.shape, ObjectShape::Cuboid { .. }))
            }
            Category::Sphere => assert!(matches!(g.shape, ObjectShape::Ball { .. })),
            Category::Cylinder | Category::Stick => {
                assert!(matches!(g.shape, ObjectShape::Cylinder { .. }))
            }
            Category::Capsule => assert!(matches!(g.shape, ObjectShape::Capsule { .. })),
            Category::Cone => assert!(
                matches!(&g.shape, ObjectShape::Compound { parts } if parts.len() == 1 && matches!(parts[0].shape, ObjectShape::Cone { .. }))
            ),
            Category::LShape | Category::TShape | Category::UShape => assert!(
                matches!(&g.shape, ObjectShape::Compound { parts } if parts.iter().all(|p| matches!(p.shape, ObjectShape::Cuboid { .. })))
            ),
            Category::Mug | Category::Bowl | Category::Ring => assert!(
                g.shape.part_count() >= 2,
                "{}: {} parts",
                s.name,
                g.shape.part_count()
            ),
            _ => {}
        }
    }
    println!("category: mean geometry time (ms), max parts");
    for (name, (t, n, parts)) in &times {
        println!(
            "  {name:>14}: {:8.2} ms  {parts} parts",
            1e3 * t / *n as f64
        );
    }
}

#[test]
fn geometry_is_deterministic() {
    let specs = sample_specs();
    for s in specs.iter().filter(|s| s.instance < 20) {
        let a = s.geometry(None).unwrap();
        let b = s.geometry(None).unwrap();
        assert_eq!(a.content_hash(), b.content_hash(), "{}", s.name);
        assert_eq!(a, b);
    }
}

#[test]
fn vhacd_cache_hits_and_recovers_from_corruption() {
    let lib = ObjectLibrary::generate(&LibraryConfig::default()).unwrap();
    let cache = tempfile::tempdir().unwrap();
    for name in ["mug_0003", "bowl_0003", "ring_0003"] {
        let spec = lib.get(name).unwrap();
        let t = Instant::now();
        let first = spec.geometry(Some(cache.path())).unwrap();
        let t_first = t.elapsed();
        assert_eq!(first.decomposition, DecompositionSource::Computed);

        let t = Instant::now();
        let second = spec.geometry(Some(cache.path())).unwrap();
        let t_second = t.elapsed();
        assert_eq!(second.decomposition, DecompositionSource::CacheHit);
        assert_eq!(first.shape, second.shape, "cached hulls are bit-identical");
        println!(
            "{name}: VHACD {t_first:?}, cache hit {t_second:?}, {} hulls",
            first.shape.part_count()
        );
        assert!(t_second < t_first);

        let key = cache_key(&first.mesh, &vhacd_parameters());
        let file = cache_file(cache.path(), &key);
        assert!(file.is_file());
        let good = fs::read(&file).unwrap();

        // Flip one byte in the middle of the hull data: checksum mismatch -> recompute.
        let mut bad = good.clone();
        let mid = bad.len() / 2;
        bad[mid] ^= 0x55;
        fs::write(&file, &bad).unwrap();
        let g = spec.geometry(Some(cache.path())).unwrap();
        assert_eq!(g.decomposition, DecompositionSource::Computed);
        assert_eq!(g.shape, first.shape);
        assert_eq!(
            fs::read(&file).unwrap(),
            good,
            "rewritten cache file is valid again"
        );

        // Truncated file and garbage.
        for junk in [
            &good[..good.len() / 3],
            b"not a cache file".as_slice(),
            b"".as_slice(),
        ] {
            fs::write(&file, junk).unwrap();
            let g = spec.geometry(Some(cache.path())).unwrap();
            assert_eq!(g.decomposition, DecompositionSource::Computed);
            assert_eq!(
                spec.geometry(Some(cache.path())).unwrap().decomposition,
                DecompositionSource::CacheHit
            );
        }
    }
    // No temporary files are left behind.
    for entry in fs::read_dir(cache.path()).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        assert!(
            name.starts_with("vhacd-") && name.ends_with(".bin"),
            "stray file {name}"
        );
    }
}

#[test]
fn no_cache_always_computes() {
    let lib = ObjectLibrary::generate(&LibraryConfig::default()).unwrap();
    let spec = lib.get("mug_0001").unwrap();
    assert_eq!(
        spec.geometry(None).unwrap().decomposition,
        DecompositionSource::Computed
    );
    assert_eq!(
        spec.geometry(None).unwrap().decomposition,
        DecompositionSource::Computed
    );
}

#[test]
fn surface_samples_lie_on_the_surface_and_follow_area() {
    // Box 0.2 x 0.1 x 0.05: face areas (+-x: 0.005, +-y: 0.01, +-z: 0.02 each).
    let spec = ObjectSpec {
        category: Some(Category::Box),
        category_name: "box".into(),
        instance: 0,
        name: "box_test".into(),
        params: ShapeParams::Box {
            half_extents: [0.1, 0.05, 0.025],
        },
        density: 500.0,
        mass: 0.1,
        friction: 1.0,
        split: Split::Train,
    };
    let g = spec.geometry(None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 60_000;
    let pts = sample_surface(&g.mesh, n, &mut rng);
    assert_eq!(pts.len(), n);
    let h = [0.1f32, 0.05, 0.025];
    let mut counts = [0usize; 3];
    for p in &pts {
        let on: Vec<usize> = (0..3)
            .filter(|&k| (p[k].abs() - h[k]).abs() < 1e-5)
            .collect();
        assert!(!on.is_empty(), "{p:?} is not on the box surface");
        assert!((0..3).all(|k| p[k].abs() <= h[k] + 1e-5));
        counts[on[0]] += 1;
    }
    let total = 2.0 * (0.005 + 0.01 + 0.02);
    for (k, a) in [0.005f32, 0.01, 0.02].iter().enumerate() {
        let expect = 2.0 * a / total;
        let got = counts[k] as f32 / n as f32;
        assert!((got - expect).abs() < 0.01, "axis {k}: {got} vs {expect}");
    }
    let again = sample_surface(&g.mesh, n, &mut ChaCha8Rng::seed_from_u64(5));
    assert_eq!(pts, again, "same rng seed gives the same samples");
    assert!(sample_surface(&TriMeshData::default(), 10, &mut rng).is_empty());
}
