//! VHACD convex decomposition with an on-disk cache.
//!
//! Cache files are named `vhacd-<key>.bin` where `<key>` is the hex SHA-256 of
//! ([`CACHE_FORMAT_VERSION`], the mesh bytes, the VHACD parameters). Layout
//! (little-endian): magic `OBJLVHAC`, format version `u32`, key `[u8; 32]`,
//! hull count `u32`, then per hull a point count `u32` and `3 * count` `f32`s,
//! and finally the SHA-256 of every preceding byte. A file that fails any check
//! is ignored and recomputed.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use parry3d::math::Vector;
use parry3d::shape::SharedShape;
use parry3d::transformation::vhacd::{VHACDParameters, VHACD};
use parry3d::transformation::voxelization::FillMode;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::error::{ObjectError, Result};
use super::hash::{to_hex, Canon};
use super::mesh::TriMeshData;

/// Version of the cache key derivation and file layout; bump to invalidate old caches.
pub const CACHE_FORMAT_VERSION: u32 = 1;
const MAGIC: &[u8; 8] = b"OBJLVHAC";

/// Where the convex parts of a geometry came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecompositionSource {
    /// Built analytically (native primitive, hull or primitive compound); no VHACD.
    Analytic,
    /// VHACD ran in this call (and the result was stored if a cache was given).
    Computed,
    /// Hulls were read from a valid cache file.
    CacheHit,
}

/// The VHACD parameters used by the library: modest resolution and part
/// count so one decomposition stays well under a second (about 0.1-0.25 s for
/// mugs, bowls and rings in an optimised build; see `examples/vhacd_bench.rs`).
pub fn vhacd_parameters() -> VHACDParameters {
    VHACDParameters {
        resolution: 48,
        concavity: 0.002,
        max_convex_hulls: 32,
        plane_downsampling: 4,
        convex_hull_downsampling: 4,
        fill_mode: FillMode::FloodFill {
            detect_cavities: false,
        },
        ..VHACDParameters::default()
    }
}

fn encode_params(c: &mut Canon, p: &VHACDParameters) {
    c.f32(p.concavity);
    c.f32(p.alpha);
    c.f32(p.beta);
    c.u32(p.resolution);
    c.u32(p.plane_downsampling);
    c.u32(p.convex_hull_downsampling);
    c.str(&format!("{:?}", p.fill_mode));
    c.u8(p.convex_hull_approximation as u8);
    c.u32(p.max_convex_hulls);
}

/// Cache key of a (mesh, parameters) pair.
pub fn cache_key(mesh: &TriMeshData, params: &VHACDParameters) -> [u8; 32] {
    let mut c = Canon::new("objlib/vhacd-cache");
    c.u32(CACHE_FORMAT_VERSION);
    c.bytes(&mesh.to_le_bytes());
    encode_params(&mut c, params);
    c.finish()
}

/// Path of the cache file for `key` inside `dir`.
pub fn cache_file(dir: &Path, key: &[u8; 32]) -> PathBuf {
    dir.join(format!("vhacd-{}.bin", to_hex(key)))
}

fn encode_file(key: &[u8; 32], hulls: &[Vec<[f32; 3]>]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(MAGIC);
    b.extend(CACHE_FORMAT_VERSION.to_le_bytes());
    b.extend_from_slice(key);
    b.extend((hulls.len() as u32).to_le_bytes());
    for h in hulls {
        b.extend((h.len() as u32).to_le_bytes());
        for p in h {
            for x in p {
                b.extend(x.to_bits().to_le_bytes());
            }
        }
    }
    let digest: [u8; 32] = Sha256::digest(&b).into();
    b.extend_from_slice(&digest);
    b
}

fn decode_file(bytes: &[u8], key: &[u8; 32]) -> Option<Vec<Vec<[f32; 3]>>> {
    if bytes.len() < 8 + 4 + 32 + 4 + 32 {
        return None;
    }
    let (body, digest) = bytes.split_at(bytes.len() - 32);
    let expect: [u8; 32] = Sha256::digest(body).into();
    if expect.as_slice() != digest || &body[..8] != MAGIC || &body[12..44] != key {
        return None;
    }
    let mut pos = 8;
    let rd_u32 = |pos: &mut usize| -> Option<u32> {
        let v = u32::from_le_bytes(body.get(*pos..*pos + 4)?.try_into().ok()?);
        *pos += 4;
        Some(v)
    };
    if rd_u32(&mut pos)? != CACHE_FORMAT_VERSION {
        return None;
    }
    pos += 32;
    let n = rd_u32(&mut pos)? as usize;
    let mut hulls = Vec::with_capacity(n.min(1024));
    for _ in 0..n {
        let m = rd_u32(&mut pos)? as usize;
        let mut h = Vec::with_capacity(m.min(1 << 16));
        for _ in 0..m {
            let x = f32::from_bits(rd_u32(&mut pos)?);
            let y = f32::from_bits(rd_u32(&mut pos)?);
            let z = f32::from_bits(rd_u32(&mut pos)?);
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                return None;
            }
            h.push([x, y, z]);
        }
        hulls.push(h);
    }
    (pos == body.len() && !hulls.is_empty()).then_some(hulls)
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `bytes` to `path` atomically (temporary file in the same directory, then rename).
fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}-{}",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("cache"),
        std::process::id(),
        TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    fs::write(&tmp, bytes)?;
    fs::rename(&tmp, path).inspect_err(|_| {
        let _ = fs::remove_file(&tmp);
    })
}

/// Runs VHACD on `mesh` and returns the convex hull point sets (m, mesh frame).
/// Hulls that parry cannot turn into a convex shape (flat, < 4 points) are dropped.
pub fn run_vhacd(
    mesh: &TriMeshData,
    params: &VHACDParameters,
    what: &str,
) -> Result<Vec<Vec<[f32; 3]>>> {
    let pts: Vec<Vector> = mesh
        .vertices
        .iter()
        .map(|v| Vector::from_array(*v))
        .collect();
    let dec = VHACD::decompose(params, &pts, &mesh.indices, true);
    let hulls: Vec<Vec<[f32; 3]>> = dec
        .compute_exact_convex_hulls(&pts, &mesh.indices)
        .into_iter()
        .filter(|(v, _)| v.len() >= 4 && SharedShape::convex_hull(v).is_some())
        .map(|(v, _)| v.iter().map(|p| p.to_array()).collect())
        .collect();
    if hulls.is_empty() {
        return Err(ObjectError::Geometry {
            what: what.to_string(),
            message: "VHACD produced no usable convex part".into(),
        });
    }
    Ok(hulls)
}

/// Result of [`decompose_cached`].
#[derive(Clone, Debug, PartialEq)]
pub struct Decomposition {
    /// Convex hull point sets in the mesh frame (m).
    pub hulls: Vec<Vec<[f32; 3]>>,
    /// Whether the hulls were computed or read from the cache.
    pub source: DecompositionSource,
    /// Wall time spent, including cache I/O (s).
    pub seconds: f64,
}

/// Decomposes `mesh` with [`vhacd_parameters`], using `cache` (a directory) when
/// given: a valid cache file is returned as [`DecompositionSource::CacheHit`];
/// a missing, corrupted or mismatching one is recomputed and rewritten.
pub fn decompose_cached(
    mesh: &TriMeshData,
    cache: Option<&Path>,
    what: &str,
) -> Result<Decomposition> {
    let start = Instant::now();
    let params = vhacd_parameters();
    let key = cache_key(mesh, &params);
    if let Some(dir) = cache {
        let file = cache_file(dir, &key);
        if let Ok(bytes) = fs::read(&file) {
            if let Some(hulls) = decode_file(&bytes, &key) {
                return Ok(Decomposition {
                    hulls,
                    source: DecompositionSource::CacheHit,
                    seconds: start.elapsed().as_secs_f64(),
                });
            }
        }
    }
    let hulls = run_vhacd(mesh, &params, what)?;
    if let Some(dir) = cache {
        let file = cache_file(dir, &key);
        write_atomic(&file, &encode_file(&key, &hulls))
            .map_err(|source| ObjectError::CacheWrite { path: file, source })?;
    }
    Ok(Decomposition {
        hulls,
        source: DecompositionSource::Computed,
        seconds: start.elapsed().as_secs_f64(),
    })
}
