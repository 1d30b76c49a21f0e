//! Triangle meshes: construction helpers, integral properties and surface sampling.

use std::collections::HashMap;

use rand::Rng;
use serde::{Deserialize, Serialize};

/// An indexed triangle mesh in metres; triangles are counter-clockwise seen
/// from outside (outward normals) for the meshes this library builds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriMeshData {
    /// Vertex positions (m).
    pub vertices: Vec<[f32; 3]>,
    /// Triangles as indices into `vertices`.
    pub indices: Vec<[u32; 3]>,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f64; 3] {
    [
        a[0] as f64 - b[0] as f64,
        a[1] as f64 - b[1] as f64,
        a[2] as f64 - b[2] as f64,
    ]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

impl TriMeshData {
    /// Signed enclosed volume (m³) and volume centroid (m), by the divergence
    /// theorem in f64. Components are summed, so overlapping closed components
    /// count their overlap twice. Returns a zero centroid for zero volume.
    pub fn volume_and_centroid(&self) -> (f64, [f64; 3]) {
        let mut vol = 0.0f64;
        let mut c = [0.0f64; 3];
        for t in &self.indices {
            let a = self.vertices[t[0] as usize].map(|v| v as f64);
            let b = self.vertices[t[1] as usize].map(|v| v as f64);
            let d = self.vertices[t[2] as usize].map(|v| v as f64);
            let v6 = a[0] * (b[1] * d[2] - b[2] * d[1]) - a[1] * (b[0] * d[2] - b[2] * d[0])
                + a[2] * (b[0] * d[1] - b[1] * d[0]);
            vol += v6;
            for k in 0..3 {
                c[k] += v6 * (a[k] + b[k] + d[k]);
            }
        }
        if vol.abs() < 1e-30 {
            return (0.0, [0.0; 3]);
        }
        let centroid = [c[0] / (4.0 * vol), c[1] / (4.0 * vol), c[2] / (4.0 * vol)];
        (vol / 6.0, centroid)
    }

    /// Enclosed volume (m³), see [`TriMeshData::volume_and_centroid`].
    pub fn volume(&self) -> f32 {
        self.volume_and_centroid().0 as f32
    }

    /// Total surface area (m²).
    pub fn surface_area(&self) -> f32 {
        self.triangle_areas().iter().sum::<f64>() as f32
    }

    fn triangle_areas(&self) -> Vec<f64> {
        self.indices
            .iter()
            .map(|t| {
                let a = self.vertices[t[0] as usize];
                let n = cross(
                    sub(self.vertices[t[1] as usize], a),
                    sub(self.vertices[t[2] as usize], a),
                );
                0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
            })
            .collect()
    }

    /// Axis-aligned bounds `(min, max)` of the vertices (m); zeros for an empty mesh.
    pub fn aabb(&self) -> ([f32; 3], [f32; 3]) {
        if self.vertices.is_empty() {
            return ([0.0; 3], [0.0; 3]);
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in &self.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        (lo, hi)
    }

    /// Translates every vertex by `t` (m).
    pub fn translate(&mut self, t: [f32; 3]) {
        for v in &mut self.vertices {
            for k in 0..3 {
                v[k] += t[k];
            }
        }
    }

    /// Reverses the winding of every triangle.
    pub fn flip_orientation(&mut self) {
        for t in &mut self.indices {
            t.swap(1, 2);
        }
    }

    /// Flips the winding if the signed volume is negative, so normals point outward.
    pub fn orient_outward(&mut self) {
        if self.volume_and_centroid().0 < 0.0 {
            self.flip_orientation();
        }
    }

    /// Appends `other` as a separate component.
    pub fn append(&mut self, other: &TriMeshData) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.indices.extend(
            other
                .indices
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }

    /// Whether the mesh is closed and consistently oriented: every directed edge
    /// appears exactly once and its reverse exactly once (a watertight 2-manifold
    /// per component, without degenerate triangles).
    pub fn is_watertight(&self) -> bool {
        if self.indices.is_empty() {
            return false;
        }
        let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &self.indices {
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return false;
            }
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        edges
            .iter()
            .all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1))
    }

    /// Little-endian byte encoding (vertex count, vertices, triangle count, triangles);
    /// this is what cache keys and content hashes are computed from.
    pub fn to_le_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(16 + self.vertices.len() * 12 + self.indices.len() * 12);
        out.extend((self.vertices.len() as u64).to_le_bytes());
        for v in &self.vertices {
            for x in v {
                let x = if *x == 0.0 { 0.0f32 } else { *x };
                out.extend(x.to_bits().to_le_bytes());
            }
        }
        out.extend((self.indices.len() as u64).to_le_bytes());
        for t in &self.indices {
            for i in t {
                out.extend(i.to_le_bytes());
            }
        }
        out
    }
}

/// Samples `n` points uniformly over the surface of `mesh` (probability
/// proportional to area), in the mesh frame (m). Returns an empty vector for
/// a mesh without area.
pub fn sample_surface(mesh: &TriMeshData, n: usize, rng: &mut impl Rng) -> Vec<[f32; 3]> {
    let areas = mesh.triangle_areas();
    let mut cdf = Vec::with_capacity(areas.len());
    let mut acc = 0.0f64;
    for a in &areas {
        acc += a;
        cdf.push(acc);
    }
    if acc <= 0.0 {
        return Vec::new();
    }
    (0..n)
        .map(|_| {
            let x = rng.random::<f64>() * acc;
            let i = cdf.partition_point(|&c| c <= x).min(cdf.len() - 1);
            let t = mesh.indices[i];
            let (a, b, c) = (
                mesh.vertices[t[0] as usize],
                mesh.vertices[t[1] as usize],
                mesh.vertices[t[2] as usize],
            );
            let r1 = rng.random::<f32>().sqrt();
            let r2 = rng.random::<f32>();
            let (wa, wb, wc) = (1.0 - r1, r1 * (1.0 - r2), r1 * r2);
            [
                wa * a[0] + wb * b[0] + wc * c[0],
                wa * a[1] + wb * b[1] + wc * c[1],
                wa * a[2] + wb * b[2] + wc * c[2],
            ]
        })
        .collect()
}

/// Closed box mesh between `lo` and `hi` (m), outward winding.
pub(crate) fn box_mesh(lo: [f32; 3], hi: [f32; 3]) -> TriMeshData {
    let vertices = (0..8)
        .map(|i| {
            [
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ]
        })
        .collect();
    let quads = [
        [0, 4, 6, 2],
        [1, 3, 7, 5],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 2, 3, 1],
        [4, 5, 7, 6],
    ];
    let mut indices = Vec::new();
    for q in quads {
        indices.push([q[0], q[1], q[2]]);
        indices.push([q[0], q[2], q[3]]);
    }
    TriMeshData { vertices, indices }
}

/// Surface of revolution about +Y of a closed (r, y) profile polygon, `segs`
/// segments around; profile points with `r <= 0` become single axis vertices.
/// Vertex `j` of each ring lies at angle `2πj/segs` from +X towards +Z.
pub(crate) fn lathe(profile: &[[f32; 2]], segs: usize) -> TriMeshData {
    let mut m = TriMeshData::default();
    // For each profile point, the indices of its ring (one entry for a pole).
    let rings: Vec<Vec<u32>> = profile
        .iter()
        .map(|&[r, y]| {
            if r <= 1e-9 {
                m.vertices.push([0.0, y, 0.0]);
                vec![m.vertices.len() as u32 - 1]
            } else {
                (0..segs)
                    .map(|j| {
                        let th = std::f32::consts::TAU * j as f32 / segs as f32;
                        m.vertices.push([r * th.cos(), y, r * th.sin()]);
                        m.vertices.len() as u32 - 1
                    })
                    .collect()
            }
        })
        .collect();
    let n = profile.len();
    for k in 0..n {
        let (a, b) = (&rings[k], &rings[(k + 1) % n]);
        for j in 0..segs {
            let jn = (j + 1) % segs;
            match (a.len() == 1, b.len() == 1) {
                (true, true) => {}
                (true, false) => m.indices.push([a[0], b[jn], b[j]]),
                (false, true) => m.indices.push([a[j], a[jn], b[0]]),
                (false, false) => {
                    m.indices.push([a[j], a[jn], b[jn]]);
                    m.indices.push([a[j], b[jn], b[j]]);
                }
            }
        }
    }
    m.orient_outward();
    m
}

/// Closed latitude/longitude surface `f(eta, omega)` with `eta` in [-π/2, π/2]
/// (poles at the ends, single vertices) and `omega` in [0, 2π).
pub(crate) fn uv_surface(
    rings: usize,
    segs: usize,
    f: impl Fn(f32, f32) -> [f32; 3],
) -> TriMeshData {
    use std::f32::consts::{FRAC_PI_2, PI, TAU};
    let mut profile_rings: Vec<Vec<u32>> = Vec::new();
    let mut m = TriMeshData::default();
    m.vertices.push(f(-FRAC_PI_2, 0.0));
    profile_rings.push(vec![0]);
    for i in 1..rings {
        let eta = -FRAC_PI_2 + PI * i as f32 / rings as f32;
        let ring = (0..segs)
            .map(|j| {
                m.vertices.push(f(eta, TAU * j as f32 / segs as f32));
                m.vertices.len() as u32 - 1
            })
            .collect();
        profile_rings.push(ring);
    }
    m.vertices.push(f(FRAC_PI_2, 0.0));
    profile_rings.push(vec![m.vertices.len() as u32 - 1]);
    for k in 0..profile_rings.len() - 1 {
        let (a, b) = (&profile_rings[k], &profile_rings[k + 1]);
        for j in 0..segs {
            let jn = (j + 1) % segs;
            match (a.len() == 1, b.len() == 1) {
                (true, true) => {}
                (true, false) => m.indices.push([a[0], b[jn], b[j]]),
                (false, true) => m.indices.push([a[j], a[jn], b[0]]),
                (false, false) => {
                    m.indices.push([a[j], a[jn], b[jn]]);
                    m.indices.push([a[j], b[jn], b[j]]);
                }
            }
        }
    }
    m.orient_outward();
    m
}

/// Closed torus about +Y: tube of radius `minor` around a circle of radius `major` in XZ.
pub(crate) fn torus(major: f32, minor: f32, seg_major: usize, seg_minor: usize) -> TriMeshData {
    use std::f32::consts::TAU;
    let mut m = TriMeshData::default();
    for i in 0..seg_major {
        let th = TAU * i as f32 / seg_major as f32;
        for j in 0..seg_minor {
            let ph = TAU * j as f32 / seg_minor as f32;
            let rr = major + minor * ph.cos();
            m.vertices
                .push([rr * th.cos(), minor * ph.sin(), rr * th.sin()]);
        }
    }
    let id = |i: usize, j: usize| ((i % seg_major) * seg_minor + (j % seg_minor)) as u32;
    for i in 0..seg_major {
        for j in 0..seg_minor {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            m.indices.push([a, b, c]);
            m.indices.push([a, c, d]);
        }
    }
    m.orient_outward();
    m
}

/// Closed tube of radius `radius` swept along a polyline lying in the XY plane,
/// with flat end caps.
pub(crate) fn tube_xy(path: &[[f32; 3]], radius: f32, segs: usize) -> TriMeshData {
    use std::f32::consts::TAU;
    let n = path.len();
    let mut m = TriMeshData::default();
    for i in 0..n {
        let prev = path[i.saturating_sub(1)];
        let next = path[(i + 1).min(n - 1)];
        let (tx, ty) = (next[0] - prev[0], next[1] - prev[1]);
        let l = (tx * tx + ty * ty).sqrt();
        let (nx, ny) = (-ty / l, tx / l);
        for j in 0..segs {
            let ph = TAU * j as f32 / segs as f32;
            let (c, s) = (ph.cos() * radius, ph.sin() * radius);
            m.vertices
                .push([path[i][0] + c * nx, path[i][1] + c * ny, path[i][2] + s]);
        }
    }
    let ring = |i: usize, j: usize| (i * segs + j % segs) as u32;
    for i in 0..n - 1 {
        for j in 0..segs {
            let (a0, a1, b0, b1) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j),
                ring(i + 1, j + 1),
            );
            m.indices.push([a0, a1, b1]);
            m.indices.push([a0, b1, b0]);
        }
    }
    m.vertices.push(path[0]);
    let c0 = m.vertices.len() as u32 - 1;
    m.vertices.push(path[n - 1]);
    let c1 = m.vertices.len() as u32 - 1;
    for j in 0..segs {
        m.indices.push([c0, ring(0, j + 1), ring(0, j)]);
        m.indices.push([c1, ring(n - 1, j), ring(n - 1, j + 1)]);
    }
    m.orient_outward();
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn builders_are_watertight_with_expected_volume() {
        let b = box_mesh([0.0; 3], [0.1, 0.2, 0.3]);
        assert!(b.is_watertight());
        let (v, c) = b.volume_and_centroid();
        assert!((v - 0.006).abs() < 1e-9);
        assert!(
            (c[0] - 0.05).abs() < 1e-7 && (c[1] - 0.1).abs() < 1e-7 && (c[2] - 0.15).abs() < 1e-7
        );

        let cyl = lathe(&[[0.0, 0.0], [0.05, 0.0], [0.05, 0.1], [0.0, 0.1]], 64);
        assert!(cyl.is_watertight());
        let want = PI * 0.05 * 0.05 * 0.1;
        assert!((cyl.volume_and_centroid().0 - want).abs() / want < 0.01);

        let t = torus(0.05, 0.01, 64, 32);
        assert!(t.is_watertight());
        let want = 2.0 * PI * PI * 0.05 * 0.01 * 0.01;
        assert!((t.volume_and_centroid().0 - want).abs() / want < 0.02);

        let s = uv_surface(32, 64, |e, o| {
            [e.cos() * o.cos(), e.sin(), e.cos() * o.sin()]
        });
        assert!(s.is_watertight());
        assert!((s.volume_and_centroid().0 - 4.0 / 3.0 * PI).abs() < 0.03 * 4.0);

        let tube = tube_xy(
            &[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.1, 0.0]],
            0.01,
            16,
        );
        assert!(tube.is_watertight());
        assert!(tube.volume() > 0.0);
    }

    #[test]
    fn open_or_flipped_meshes_are_not_watertight() {
        let mut b = box_mesh([0.0; 3], [1.0; 3]);
        b.indices.pop();
        assert!(!b.is_watertight());
        let mut b = box_mesh([0.0; 3], [1.0; 3]);
        b.indices[0].swap(1, 2);
        assert!(!b.is_watertight());
        let mut b = box_mesh([0.0; 3], [1.0; 3]);
        b.flip_orientation();
        assert!(b.volume() < 0.0);
        b.orient_outward();
        assert!(b.volume() > 0.0);
    }
}
