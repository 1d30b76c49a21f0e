//! Farthest-point sampling (FPS) over a struct-of-arrays point set.
//!
//! Each iteration updates every point's squared distance to the picked set with
//! the newest pick and takes the farthest point as the next pick. The inner loop
//! runs over `LANES` independent lanes so it vectorises; ties go to the lowest
//! index, exactly as a scalar first-maximum scan would, so the result does not
//! depend on the lane width.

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
        let mut best = [f32::NEG_INFINITY; LANES];
        let mut best_i = [0u32; LANES];
        let full = n / LANES * LANES;
        for base in (0..full).step_by(LANES) {
            let d = &mut dist[base..base + LANES];
            let (x, y, z) = (
                &xs[base..base + LANES],
                &ys[base..base + LANES],
                &zs[base..base + LANES],
            );
            for l in 0..LANES {
                let (dx, dy, dz) = (x[l] - px, y[l] - py, z[l] - pz);
                let dd = (dx * dx + dy * dy + dz * dz).min(d[l]);
                d[l] = dd;
                let better = dd > best[l];
                best[l] = if better { dd } else { best[l] };
                best_i[l] = if better { (base + l) as u32 } else { best_i[l] };
            }
        }
        for i in full..n {
            let (dx, dy, dz) = (xs[i] - px, ys[i] - py, zs[i] - pz);
            let dd = (dx * dx + dy * dy + dz * dz).min(dist[i]);
            dist[i] = dd;
            let l = i % LANES;
            if dd > best[l] {
                best[l] = dd;
                best_i[l] = i as u32;
            }
        }
        let mut arg = (best[0], best_i[0]);
        for l in 1..LANES {
            if best[l] > arg.0 || (best[l] == arg.0 && best_i[l] < arg.1) {
                arg = (best[l], best_i[l]);
            }
        }
        last = arg.1 as usize;
        picks.push(arg.1);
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
            for i in 0..n {
                let a = p.get(i);
                let dd = (a[0] - q[0]) * (a[0] - q[0])
                    + (a[1] - q[1]) * (a[1] - q[1])
                    + (a[2] - q[2]) * (a[2] - q[2]);
                d[i] = d[i].min(dd);
                if d[i] > arg.0 {
                    arg = (d[i], i);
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
