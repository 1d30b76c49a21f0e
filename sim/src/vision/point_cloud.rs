//! The fixed-size, labelled scene point cloud P_t.

use sha2::{Digest, Sha256};

use super::fps::{farthest_point_sampling, FpsScratch};
use super::fuse::{FusedCloud, PointLabel};

/// Points per cloud in UniDexGrasp++ B.1.
pub const NUM_POINTS: usize = 1024;

/// A scene point cloud of exactly `points.len()` points (default [`NUM_POINTS`]).
///
/// The first `valid` entries are distinct farthest-point-sampled points of the
/// fused hand + object cloud, in pick order. When fewer points were seen, the
/// rest repeat the valid ones cyclically (entry i is entry i mod `valid`); when
/// none were seen, every point is (0, 0, 0) with label [`PointLabel::Object`] and
/// `valid` is 0 (check [`PointCloud::is_empty`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloud {
    /// Points in the world frame (m).
    pub points: Vec<[f32; 3]>,
    /// Label of each point.
    pub labels: Vec<PointLabel>,
    /// Number of distinct (non-padding) points.
    pub valid: usize,
}

impl PointCloud {
    /// A cloud of `n` zero points with `valid` = 0.
    pub fn empty(n: usize) -> Self {
        PointCloud {
            points: vec![[0.0; 3]; n],
            labels: vec![PointLabel::Object; n],
            valid: 0,
        }
    }

    /// True when the cameras saw no hand or object point: all points are zero padding.
    pub fn is_empty(&self) -> bool {
        self.valid == 0
    }

    /// True when padding was needed (fewer points seen than the cloud holds).
    pub fn is_padded(&self) -> bool {
        self.valid < self.points.len()
    }

    /// Number of points (including padding).
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// sha256 of the points' bit patterns, the labels and `valid`: equal hashes ⇔ equal clouds.
    pub fn content_hash(&self) -> [u8; 32] {
        let mut h = Sha256::new();
        h.update((self.valid as u64).to_le_bytes());
        for (p, l) in self.points.iter().zip(&self.labels) {
            for v in p {
                h.update(v.to_bits().to_le_bytes());
            }
            h.update([*l as u8]);
        }
        h.finalize().into()
    }

    /// Down-samples `fused` to `n` points by farthest-point sampling from the seeded
    /// start; pads by cyclic repetition when fewer than `n` exist.
    pub fn from_fused(
        fused: &FusedCloud,
        n: usize,
        seed: u64,
        scratch: &mut FpsScratch,
        picks: &mut Vec<u32>,
    ) -> Self {
        farthest_point_sampling(&fused.points, n, seed, scratch, picks);
        if picks.is_empty() {
            return PointCloud::empty(n);
        }
        let (points, labels) = (0..n)
            .map(|i| {
                let j = picks[i % picks.len()] as usize;
                (fused.points.get(j), fused.labels[j])
            })
            .unzip();
        PointCloud {
            points,
            labels,
            valid: picks.len(),
        }
    }
}
