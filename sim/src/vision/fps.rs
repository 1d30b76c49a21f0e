//! Farthest-point sampling (FPS) over a struct-of-arrays point set.
//!
//! Each iteration updates every point's squared distance to the picked set with
//! the newest pick and takes the farthest point as the next pick, in three
//! streaming passes that vectorise (update, maximum, first index of the maximum).
//! Ties go to the lowest index, exactly as a scalar first-maximum scan would.

/// Points as three coordinate arrays (m), the layout FPS streams through.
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

const LANES: usize = 8;

/// The start index FPS uses for `n` points and `seed` (a SplitMix64 hash of the seed).
pub fn fps_start(seed: u64, n: usize) -> usize {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D1_049B_133E_11EB);
    z ^= z >> 31;
    (z % n.max(1) as u64) as usize
}

/// Picks `min(k, points.len())` indices by farthest-point sampling, starting at
/// [`fps_start`]`(seed, n)`; writes them in pick order into `picks`. `dist` is
/// scratch (squared distances, m²).
// Index loops over fixed-width lanes are what lets the update vectorise.
#[allow(clippy::needless_range_loop)]
pub fn farthest_point_sampling(
    points: &PointsSoa,
    k: usize,
    seed: u64,
    dist: &mut Vec<f32>,
    picks: &mut Vec<u32>,
) {
    let n = points.len();
    picks.clear();
    if n == 0 || k == 0 {
        return;
    }
    let k = k.min(n);
    dist.clear();
    dist.resize(n, f32::INFINITY);
    let (xs, ys, zs) = (&points.x[..], &points.y[..], &points.z[..]);
    let mut last = fps_start(seed, n);
    picks.push(last as u32);
    for _ in 1..k {
        let (px, py, pz) = (xs[last], ys[last], zs[last]);
        // Pass 1: d_i = min(d_i, |p_i - p_last|²). A plain loop over zipped
        // slices, which the loop vectoriser turns into SIMD.
        for (((d, &x), &y), &z) in dist.iter_mut().zip(xs).zip(ys).zip(zs) {
            let (dx, dy, dz) = (x - px, y - py, z - pz);
            let dd = dx * dx + dy * dy + dz * dz;
            // A plain comparison (not f32::min) maps to one SIMD instruction.
            *d = if dd < *d { dd } else { *d };
        }
        // Pass 2: the maximum, in fixed-width lanes (a float max reduction is only
        // vectorised when written lane-wise); pass 3: its first index.
        let mut top = [f32::NEG_INFINITY; LANES];
        let mut chunks = dist.chunks_exact(LANES);
        for c in &mut chunks {
            for l in 0..LANES {
                top[l] = if c[l] > top[l] { c[l] } else { top[l] };
            }
        }
        let max = chunks
            .remainder()
            .iter()
            .chain(&top)
            .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
        last = dist.iter().position(|&d| d == max).unwrap_or(0);
        picks.push(last as u32);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook O(n k) scalar FPS, first maximum wins.
    fn reference(p: &PointsSoa, k: usize, seed: u64) -> Vec<u32> {
        let n = p.len();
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

    #[test]
    fn lane_fps_equals_scalar_reference_including_ties() {
        // A grid has many exactly tied distances; 1003 is not a multiple of LANES.
        let mut p = PointsSoa::default();
        for i in 0..1003 {
            p.push([(i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32]);
        }
        let (mut d, mut picks) = (Vec::new(), Vec::new());
        for seed in [0, 1, 7] {
            farthest_point_sampling(&p, 200, seed, &mut d, &mut picks);
            assert_eq!(picks, reference(&p, 200, seed));
        }
    }

    #[test]
    fn picks_are_distinct_until_points_run_out() {
        let mut p = PointsSoa::default();
        for i in 0..50 {
            p.push([i as f32 * 0.01, 0.0, 0.0]);
        }
        let (mut d, mut picks) = (Vec::new(), Vec::new());
        farthest_point_sampling(&p, 1024, 3, &mut d, &mut picks);
        let mut s = picks.clone();
        s.sort();
        s.dedup();
        assert_eq!((picks.len(), s.len()), (50, 50));
    }
}
