//! Exact farthest-point sampling (FPS) with bounding-box pruning.
//!
//! FPS keeps, for every point, its squared distance `d_i` to the picked set and picks
//! the farthest point next. Updating every `d_i` for every pick costs points × picks;
//! most of that work changes nothing, because late picks are close to few points.
//!
//! Here the points are first split into leaves of 8 to 16 points by a median k-d
//! split, and runs of eight consecutive leaves form groups. Each leaf and each group
//! keeps its bounding box and the largest `d_i` inside it. For a new pick `p`, a box
//! whose squared distance from `p` is at least that maximum cannot change (every
//! point in it is at least that far from `p`), so it is skipped, a group with all its
//! leaves. The box distance is computed with the same f32 operations, in the same
//! order, as a point distance, and IEEE rounding is monotone, so it never exceeds any
//! computed point distance inside the box: skipping is exact, and every `d_i` is
//! bit-for-bit what the plain O(points × picks) loop computes.
//!
//! The next pick is the point of largest `d_i`; ties go to the lowest input index
//! (points and boxes compare by a key of `d_i` then index), so the picks are the
//! textbook scalar scan's, whatever the tree. With the default cameras (1,800
//! points, 1,024 picks) a pick updates about four leaves of 16 points, against
//! 1,800 points for the plain loop.

/// Points as three coordinate arrays (m).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointsSoa {
    /// x coordinates (m).
    pub x: Vec<f32>,
    /// y coordinates (m).
    pub y: Vec<f32>,
    /// z coordinates (m).
    pub z: Vec<f32>,
}

impl PointsSoa {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Removes every point, keeping the allocations.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
    }

    /// Appends a point (m).
    pub fn push(&mut self, p: [f32; 3]) {
        self.x.push(p[0]);
        self.y.push(p[1]);
        self.z.push(p[2]);
    }

    /// Point `i` (m).
    pub fn get(&self, i: usize) -> [f32; 3] {
        [self.x[i], self.y[i], self.z[i]]
    }
}

/// Slots per pruning leaf: a leaf holds 8 to 16 points, padded to 16 slots.
const LEAF_SIZE: usize = 16;

/// Leaves per group, and the lane width of the box loops.
const LANES: usize = 8;

/// One leaf's points (m) or squared distances (m²), padded to [`LEAF_SIZE`] slots.
type Slots = [f32; LEAF_SIZE];

/// A squared distance `d` ≥ 0 (m², +∞ included) and an input index as one integer
/// whose order is "larger `d`, then lower index": the FPS pick is the largest key.
/// (Non-negative f32 bit patterns order as their values.) Key 0 is "nothing".
fn key(d: f32, id: u32) -> u64 {
    (u64::from(d.to_bits()) << 32) | u64::from(!id)
}

/// The squared distance of a [`key`] (m²).
fn key_d(key: u64) -> f32 {
    f32::from_bits((key >> 32) as u32)
}

/// The input index of a [`key`].
fn key_id(key: u64) -> u32 {
    !(key as u32)
}

/// Boxes (m), each with the [`key`] of its farthest point, as structure of arrays
/// padded to a multiple of [`LANES`] with empty boxes (+∞ .. −∞, key 0), which are
/// never updated or picked.
#[derive(Clone, Debug, Default)]
struct Boxes {
    lo: [Vec<f32>; 3],
    hi: [Vec<f32>; 3],
    key: Vec<u64>,
}

impl Boxes {
    fn clear(&mut self) {
        for v in self.lo.iter_mut().chain(&mut self.hi) {
            v.clear();
        }
        self.key.clear();
    }

    fn push(&mut self, lo: [f32; 3], hi: [f32; 3], key: u64) {
        for a in 0..3 {
            self.lo[a].push(lo[a]);
            self.hi[a].push(hi[a]);
        }
        self.key.push(key);
    }

    fn pad(&mut self) {
        while !self.key.len().is_multiple_of(LANES) {
            self.push([f32::INFINITY; 3], [f32::NEG_INFINITY; 3], 0);
        }
    }

    fn len(&self) -> usize {
        self.key.len()
    }

    /// Squared distance from `p` to each of the boxes `LANES c .. LANES (c + 1)`,
    /// rounded exactly as a point distance is: for every point q in a box it is ≤ the
    /// computed |q − p|² (m²; +∞ for empty boxes).
    // Index loops over fixed-width lanes are what lets them vectorise.
    #[allow(clippy::needless_range_loop)]
    fn distance2(&self, c: usize, p: [f32; 3]) -> [f32; LANES] {
        let r = c * LANES..(c + 1) * LANES;
        let mut out = [0.0; LANES];
        for a in 0..3 {
            let lo: &[f32; LANES] = self.lo[a][r.clone()].try_into().unwrap();
            let hi: &[f32; LANES] = self.hi[a][r.clone()].try_into().unwrap();
            for l in 0..LANES {
                let (below, above) = (lo[l] - p[a], p[a] - hi[l]);
                // Both are ≤ 0 when p is inside the slab.
                let g = if below > above { below } else { above };
                let g = if g > 0.0 { g } else { 0.0 };
                // 0 + gx² is exact, so this sums gx² + gy² + gz² as a point distance does.
                out[l] += g * g;
            }
        }
        out
    }
}

/// A point for the k-d split: x, y, z (m) and the input index's bits.
type Record = [f32; 4];

/// Reusable buffers of [`farthest_point_sampling`]. Its contents never affect a result.
#[derive(Clone, Debug, Default)]
pub struct FpsScratch {
    /// Leaf by leaf: the points' coordinates (m), their squared distance to the
    /// picked set (m², −∞ in padding slots) and their input indices.
    x: Vec<Slots>,
    y: Vec<Slots>,
    z: Vec<Slots>,
    d: Vec<Slots>,
    id: Vec<[u32; LEAF_SIZE]>,
    /// Each leaf's box; leaf j belongs to group j / [`LANES`].
    leaves: Boxes,
    /// Each group's box, the union of its leaves' boxes.
    groups: Boxes,
    /// The points as records for the k-d split.
    split: Vec<Record>,
    /// Split work list: ranges of `split` still to split.
    stack: Vec<(usize, usize)>,
}

/// The start index FPS uses for `n` points and `seed` (a SplitMix64 hash of the seed).
pub fn fps_start(seed: u64, n: usize) -> usize {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D1_049B_133E_11EB);
    z ^= z >> 31;
    (z % n.max(1) as u64) as usize
}

/// Picks `min(k, points.len())` indices by farthest-point sampling, starting at
/// [`fps_start`]`(seed, n)`; writes them in pick order into `picks`.
///
/// The result is exactly that of the plain loop: `d_i ← min(d_i, |p_i − p_last|²)`
/// (f32, summed x, y, z in that order) for every point, then the first index of the
/// largest `d_i`. Coordinates must be finite.
pub fn farthest_point_sampling(
    points: &PointsSoa,
    k: usize,
    seed: u64,
    scratch: &mut FpsScratch,
    picks: &mut Vec<u32>,
) {
    let n = points.len();
    picks.clear();
    if n == 0 || k == 0 {
        return;
    }
    assert!(n < u32::MAX as usize, "{n} points do not fit u32 indices");
    let s = scratch;
    s.build(points);
    let mut last = fps_start(seed, n);
    picks.push(last as u32);
    for _ in 1..k.min(n) {
        let p = points.get(last);
        let mut best = 0;
        for c in 0..s.groups.len() / LANES {
            let bound = s.groups.distance2(c, p);
            for (l, b) in bound.into_iter().enumerate() {
                let g = c * LANES + l;
                if b < key_d(s.groups.key[g]) {
                    s.groups.key[g] = s.update_group(g, p);
                }
                best = best.max(s.groups.key[g]);
            }
        }
        last = key_id(best) as usize;
        picks.push(last as u32);
    }
}

impl FpsScratch {
    /// Updates `d` in every leaf of group `g` that `p` may come closer to; returns
    /// the group's new key.
    fn update_group(&mut self, g: usize, p: [f32; 3]) -> u64 {
        let bound = self.leaves.distance2(g, p);
        let mut best = 0;
        for (l, b) in bound.into_iter().enumerate() {
            let j = g * LANES + l;
            if b < key_d(self.leaves.key[j]) {
                self.leaves.key[j] = update_leaf(
                    &self.x[j],
                    &self.y[j],
                    &self.z[j],
                    &mut self.d[j],
                    &self.id[j],
                    p,
                );
            }
            best = best.max(self.leaves.key[j]);
        }
        best
    }

    /// Splits `points` into leaves (median split along the widest box axis, until at
    /// most [`LEAF_SIZE`] points remain), groups of [`LANES`] consecutive leaves,
    /// and resets every distance to +∞.
    fn build(&mut self, points: &PointsSoa) {
        let mut split = std::mem::take(&mut self.split);
        split.clear();
        split.extend((0..points.len()).map(|i| {
            [
                points.x[i],
                points.y[i],
                points.z[i],
                f32::from_bits(i as u32),
            ]
        }));
        for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.d] {
            v.clear();
        }
        self.id.clear();
        self.leaves.clear();
        self.stack.clear();
        self.stack.push((0, split.len()));
        while let Some((start, end)) = self.stack.pop() {
            let node = &mut split[start..end];
            let (lo, hi) = bounds(node);
            if node.len() <= LEAF_SIZE {
                self.push_leaf(node, lo, hi);
                continue;
            }
            let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
            let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
                0
            } else if ext[1] >= ext[2] {
                1
            } else {
                2
            };
            let mid = node.len() / 2;
            // Which of two equal coordinates goes left is immaterial: the picks do
            // not depend on the tree, only the time does.
            node.select_nth_unstable_by(mid, |a, b| a[axis].total_cmp(&b[axis]));
            // Pushed right first so that leaves come out left to right.
            self.stack.push((start + mid, end));
            self.stack.push((start, start + mid));
        }
        self.split = split;
        self.leaves.pad();
        self.groups.clear();
        for g in 0..self.leaves.len() / LANES {
            let r = g * LANES..(g + 1) * LANES;
            let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for a in 0..3 {
                lo[a] = self.leaves.lo[a][r.clone()]
                    .iter()
                    .fold(lo[a], |m, &v| m.min(v));
                hi[a] = self.leaves.hi[a][r.clone()]
                    .iter()
                    .fold(hi[a], |m, &v| m.max(v));
            }
            let key = self.leaves.key[r].iter().copied().max().unwrap_or(0);
            self.groups.push(lo, hi, key);
        }
        self.groups.pad();
    }

    /// Appends the leaf of the point records `node` with box `lo .. hi`.
    fn push_leaf(&mut self, node: &[Record], lo: [f32; 3], hi: [f32; 3]) {
        let mut slots = [[0.0; LEAF_SIZE]; 3];
        let mut id = [u32::MAX; LEAF_SIZE];
        let mut d = [f32::NEG_INFINITY; LEAF_SIZE];
        for (s, r) in node.iter().enumerate() {
            id[s] = r[3].to_bits();
            d[s] = f32::INFINITY;
            for a in 0..3 {
                slots[a][s] = r[a];
            }
        }
        let [x, y, z] = slots;
        self.x.push(x);
        self.y.push(y);
        self.z.push(z);
        self.d.push(d);
        self.id.push(id);
        let low = id.iter().copied().min().unwrap_or(u32::MAX);
        self.leaves.push(lo, hi, key(f32::INFINITY, low));
    }
}

/// `d ← min(d, |q − p|²)` over one leaf's slots; returns the leaf's new [`key`].
// Index loops over fixed-width slots are what lets the loops vectorise.
#[allow(clippy::needless_range_loop)]
fn update_leaf(
    x: &Slots,
    y: &Slots,
    z: &Slots,
    d: &mut Slots,
    id: &[u32; LEAF_SIZE],
    p: [f32; 3],
) -> u64 {
    // Four running maxima, one per SIMD lane, so that the maximum comes with the update.
    let mut m = [f32::NEG_INFINITY; 4];
    for c in 0..LEAF_SIZE / 4 {
        for l in 0..4 {
            let i = 4 * c + l;
            let (dx, dy, dz) = (x[i] - p[0], y[i] - p[1], z[i] - p[2]);
            let dd = dx * dx + dy * dy + dz * dz;
            // A plain comparison (not f32::min) maps to one SIMD instruction. Padding
            // slots hold −∞ and stay so.
            let v = if dd < d[i] { dd } else { d[i] };
            d[i] = v;
            m[l] = if v > m[l] { v } else { m[l] };
        }
    }
    let (a, b) = (m[0].max(m[1]), m[2].max(m[3]));
    let max = a.max(b);
    let mut hits = 0u32;
    for i in 0..LEAF_SIZE {
        hits |= u32::from(d[i] == max) << i;
    }
    // The lowest input index among the slots at the maximum (almost always one).
    let mut low = u32::MAX;
    while hits != 0 {
        low = low.min(id[hits.trailing_zeros() as usize]);
        hits &= hits - 1;
    }
    key(max, low)
}

/// Bounding box of point records (m).
// Index loops over the record's lanes are what lets them vectorise.
#[allow(clippy::needless_range_loop)]
fn bounds(node: &[Record]) -> ([f32; 3], [f32; 3]) {
    // Four independent accumulators, so that consecutive records do not wait on
    // each other. Plain comparisons (coordinates are finite) map to SIMD min / max.
    let mut lo = [[f32::INFINITY; 4]; 4];
    let mut hi = [[f32::NEG_INFINITY; 4]; 4];
    let mut chunks = node.chunks_exact(4);
    for c in &mut chunks {
        for j in 0..4 {
            for a in 0..4 {
                lo[j][a] = if c[j][a] < lo[j][a] {
                    c[j][a]
                } else {
                    lo[j][a]
                };
                hi[j][a] = if c[j][a] > hi[j][a] {
                    c[j][a]
                } else {
                    hi[j][a]
                };
            }
        }
    }
    for (j, r) in chunks.remainder().iter().enumerate() {
        for a in 0..4 {
            lo[j][a] = if r[a] < lo[j][a] { r[a] } else { lo[j][a] };
            hi[j][a] = if r[a] > hi[j][a] { r[a] } else { hi[j][a] };
        }
    }
    let (mut l, mut h) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for j in 0..4 {
        for a in 0..3 {
            l[a] = l[a].min(lo[j][a]);
            h[a] = h[a].max(hi[j][a]);
        }
    }
    (l, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook O(n k) scalar FPS, first maximum wins.
    fn reference(p: &PointsSoa, k: usize, seed: u64) -> Vec<u32> {
        let n = p.len();
        if n == 0 || k == 0 {
            return Vec::new();
        }
        let mut d = vec![f32::INFINITY; n];
        let mut last = fps_start(seed, n);
        let mut out = vec![last as u32];
        while out.len() < k.min(n) {
            let q = p.get(last);
            let mut arg = (f32::NEG_INFINITY, 0);
            for (i, di) in d.iter_mut().enumerate() {
                let a = p.get(i);
                let dd = (a[0] - q[0]) * (a[0] - q[0])
                    + (a[1] - q[1]) * (a[1] - q[1])
                    + (a[2] - q[2]) * (a[2] - q[2]);
                *di = di.min(dd);
                if *di > arg.0 {
                    arg = (*di, i);
                }
            }
            last = arg.1;
            out.push(last as u32);
        }
        out
    }

    /// Random clouds of several kinds: uniform in a box, tight blobs, points on a
    /// sphere, and a coarse lattice with duplicated points (many exact ties).
    fn random_cloud(kind: usize, n: usize, seed: u64) -> PointsSoa {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut p = PointsSoa::default();
        let centres: Vec<[f32; 3]> = (0..4).map(|_| rng.random::<[f32; 3]>()).collect();
        for i in 0..n {
            let u: [f32; 3] = rng.random();
            p.push(match kind {
                0 => [u[0] * 0.3 - 0.15, u[1] * 0.3 - 0.15, u[2] * 0.2],
                1 => {
                    let c = centres[i % 4];
                    [c[0] + 0.01 * u[0], c[1] + 0.01 * u[1], c[2] + 0.01 * u[2]]
                }
                2 => {
                    let (th, z) = (u[0] * std::f32::consts::TAU, 2.0 * u[1] - 1.0);
                    let r = (1.0 - z * z).sqrt() * 0.05;
                    [r * th.cos(), r * th.sin(), 0.05 * z]
                }
                _ => u.map(|v| (v * 4.0).floor() * 0.01),
            });
        }
        p
    }

    #[test]
    fn pruned_fps_equals_the_scalar_reference_on_random_clouds() {
        // One scratch for every case: what it held before never changes a result.
        let (mut s, mut picks) = (FpsScratch::default(), Vec::new());
        for kind in 0..4 {
            for (case, &n) in [1, 2, 15, 16, 17, 33, 257, 1003, 1799, 3000]
                .iter()
                .enumerate()
            {
                let p = random_cloud(kind, n, (kind * 100 + case) as u64);
                for k in [1, 2, n / 2, 1024, n + 5] {
                    let seed = (n * 31 + k) as u64;
                    farthest_point_sampling(&p, k, seed, &mut s, &mut picks);
                    assert_eq!(picks, reference(&p, k, seed), "kind {kind}, n {n}, k {k}");
                }
            }
        }
    }

    #[test]
    fn pruned_fps_equals_scalar_reference_including_ties() {
        // A grid has many exactly tied distances; 1003 is not a multiple of LEAF_SIZE.
        let mut p = PointsSoa::default();
        for i in 0..1003 {
            p.push([(i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32]);
        }
        let (mut s, mut picks) = (FpsScratch::default(), Vec::new());
        for seed in [0, 1, 7] {
            farthest_point_sampling(&p, 200, seed, &mut s, &mut picks);
            assert_eq!(picks, reference(&p, 200, seed));
        }
    }

    #[test]
    fn picks_are_distinct_until_points_run_out() {
        let mut p = PointsSoa::default();
        for i in 0..50 {
            p.push([i as f32 * 0.01, 0.0, 0.0]);
        }
        let (mut s, mut picks) = (FpsScratch::default(), Vec::new());
        farthest_point_sampling(&p, 1024, 3, &mut s, &mut picks);
        let mut sorted = picks.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!((picks.len(), sorted.len()), (50, 50));
    }
}
