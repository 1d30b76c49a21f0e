//! Back-projection of the depth images, fusion of the views, segmentation and cropping.

use super::camera::CameraRays;
use super::fps::PointsSoa;
use super::noise::{DepthNoise, NoiseConfig};
use super::render::{DepthImage, Segment};

/// Segmentation label of a cloud point: which kind of collider its pixel's ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(u8)]
pub enum PointLabel {
    /// A point on the hand.
    Hand = 1,
    /// A point on the object.
    Object = 2,
}

impl PointLabel {
    /// The label as the number written to logs (hand 1, object 2).
    pub fn value(self) -> f32 {
        self as u8 as f32
    }
}

/// Which fused points are kept. Table and background pixels are always dropped
/// (the cloud is of the hand and the object, UniDexGrasp++ B.1).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CropConfig {
    /// Points at or below this height are dropped as table (m). Default 0.002.
    pub table_z: f32,
    /// Lower corner of the workspace box; points outside it are dropped (m).
    /// Default (-0.4, -0.4, -0.1).
    pub workspace_min: [f32; 3],
    /// Upper corner of the workspace box (m). Default (0.4, 0.4, 0.8).
    pub workspace_max: [f32; 3],
}

impl Default for CropConfig {
    fn default() -> Self {
        CropConfig {
            table_z: 0.002,
            workspace_min: [-0.4, -0.4, -0.1],
            workspace_max: [0.4, 0.4, 0.8],
        }
    }
}

impl CropConfig {
    /// True when a point (m) survives the crop.
    pub fn keeps(&self, p: [f32; 3]) -> bool {
        p[2] > self.table_z
            && (0..3).all(|i| p[i] >= self.workspace_min[i] && p[i] <= self.workspace_max[i])
    }
}

/// The fused, segmented, cropped scene cloud before down-sampling.
#[derive(Clone, Debug, Default)]
pub struct FusedCloud {
    /// Points in the world frame (m), camera by camera in row-major pixel order.
    pub points: PointsSoa,
    /// Label of each point.
    pub labels: Vec<PointLabel>,
}

impl FusedCloud {
    /// Removes every point, keeping the allocations.
    pub fn clear(&mut self) {
        self.points.clear();
        self.labels.clear();
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }
}

/// Appends the hand and object pixels of camera `index`'s `image` to `out` as world
/// points, after the noise model and the crop.
pub(crate) fn fuse_view(
    cam: &CameraRays,
    index: usize,
    image: &DepthImage,
    crop: &CropConfig,
    noise: &NoiseConfig,
    frame: u64,
    out: &mut FusedCloud,
) {
    let mut rng = (!noise.is_off()).then(|| DepthNoise::new(noise, frame, index));
    let (near, far) = (cam.config.near, cam.config.far);
    for (k, (&t, &s)) in image.depth.iter().zip(&image.segment).enumerate() {
        let label = match s {
            Segment::Hand => PointLabel::Hand,
            Segment::Object => PointLabel::Object,
            Segment::Background | Segment::Table => continue,
        };
        let t = match rng.as_mut() {
            Some(n) => match n.apply(t) {
                Some(t) => t,
                None => continue,
            },
            None => t,
        };
        if !(t >= near && t <= far) {
            continue;
        }
        let p = cam.origin + t * cam.dirs[k];
        let p = [p.x, p.y, p.z];
        if crop.keeps(p) {
            out.points.push(p);
            out.labels.push(label);
        }
    }
}
