//! Vision observations: the segmented scene point cloud P_t of UniDexGrasp++ B.1.
//!
//! Five depth cameras ([`CameraRig::unidexgrasp`]) are rendered by ray casting
//! against the hand and object colliders ([`render`](self) module docs), each hit
//! pixel is back-projected to a world point labelled by the collider kind it hit,
//! the views are fused, the table and everything outside the workspace box are
//! cropped, and farthest-point sampling reduces the cloud to exactly 1,024 points.
//!
//! Everything is a pure function of the world state, the [`VisionConfig`] and the
//! frame number (which seeds the optional noise): scratch buffers only hold
//! allocations, so results never depend on which thread or scratch rendered them.

mod camera;
mod fps;
mod fuse;
mod noise;
mod observe;
mod point_cloud;
mod render;

pub use camera::{CameraConfig, CameraRig, DEFAULT_FOV_DEG, DEFAULT_RESOLUTION};
pub use fps::{farthest_point_sampling, fps_start, FpsScratch, PointsSoa};
pub use fuse::{CropConfig, FusedCloud, PointLabel};
pub use noise::NoiseConfig;
pub use point_cloud::{PointCloud, NUM_POINTS};
pub use render::Segment;

use camera::CameraRays;
use render::{DepthImage, FrameCollider};

use crate::world::GraspWorld;

/// Everything that defines a point-cloud observation.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionConfig {
    /// The cameras. Default: the five cameras of UniDexGrasp++ B.1.
    pub rig: CameraRig,
    /// Table and workspace crop.
    pub crop: CropConfig,
    /// Depth noise and dropout. Default off.
    pub noise: NoiseConfig,
    /// Points per cloud. Default [`NUM_POINTS`] (1,024).
    pub num_points: usize,
    /// Seed of the farthest-point-sampling start index. Default 0.
    pub fps_seed: u64,
}

impl Default for VisionConfig {
    fn default() -> Self {
        VisionConfig {
            rig: CameraRig::default(),
            crop: CropConfig::default(),
            noise: NoiseConfig::default(),
            num_points: NUM_POINTS,
            fps_seed: 0,
        }
    }
}

/// Reusable buffers for rendering; one per thread. Its contents never affect a result.
#[derive(Debug, Default)]
pub struct VisionScratch {
    cameras: Vec<CameraRays>,
    colliders: Vec<FrameCollider>,
    order: Vec<(f32, usize)>,
    image: DepthImage,
    fused: FusedCloud,
    fps: FpsScratch,
    picks: Vec<u32>,
}

impl VisionScratch {
    /// The fused cloud of the last [`fuse_scene`] or [`render_point_cloud`] call.
    pub fn fused(&self) -> &FusedCloud {
        &self.fused
    }

    fn prepare(&mut self, rig: &CameraRig) {
        let same = self.cameras.len() == rig.cameras.len()
            && self
                .cameras
                .iter()
                .zip(&rig.cameras)
                .all(|(a, b)| a.config == *b);
        if !same {
            self.cameras = rig.cameras.iter().map(CameraRays::new).collect();
        }
    }
}

/// Renders every camera of `cfg.rig` and fuses the views into the segmented,
/// cropped cloud of all visible hand and object points. `frame` seeds the noise
/// model (use the control step).
pub fn fuse_scene<'s>(
    world: &GraspWorld,
    cfg: &VisionConfig,
    frame: u64,
    scratch: &'s mut VisionScratch,
) -> &'s FusedCloud {
    scratch.prepare(&cfg.rig);
    let s = &mut *scratch;
    render::frame_colliders(world, &mut s.colliders);
    s.fused.clear();
    for (i, cam) in s.cameras.iter().enumerate() {
        render::render(world, cam, &s.colliders, &mut s.order, &mut s.image);
        fuse::fuse_view(cam, i, &s.image, &cfg.crop, &cfg.noise, frame, &mut s.fused);
    }
    &scratch.fused
}

/// The scene point cloud P_t of `world`: [`fuse_scene`], then farthest-point
/// sampling to `cfg.num_points` points (padded as [`PointCloud`] describes).
pub fn render_point_cloud(
    world: &GraspWorld,
    cfg: &VisionConfig,
    frame: u64,
    scratch: &mut VisionScratch,
) -> PointCloud {
    fuse_scene(world, cfg, frame, scratch);
    PointCloud::from_fused(
        &scratch.fused,
        cfg.num_points,
        cfg.fps_seed,
        &mut scratch.fps,
        &mut scratch.picks,
    )
}
