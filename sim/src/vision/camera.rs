//! Pinhole depth cameras and the five-camera rig of UniDexGrasp++ B.1.

use rapier3d::math::Vector;

/// One pinhole depth camera, in the world frame (z up, table top at z = 0).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Optical centre (m). Default (0.5, 0, 0.05).
    pub position: [f32; 3],
    /// Point the optical axis passes through (m). Default (0, 0, 0.05).
    pub look_at: [f32; 3],
    /// Image width (pixels). Default [`DEFAULT_RESOLUTION`].
    pub width: usize,
    /// Image height (pixels). Default [`DEFAULT_RESOLUTION`].
    pub height: usize,
    /// Vertical field of view (degrees). Default [`DEFAULT_FOV_DEG`].
    pub fov_y_deg: f32,
    /// Near clip distance along the optical axis (m): closer surfaces block the
    /// pixel but give no point. Default 0.01.
    pub near: f32,
    /// Far clip distance along the optical axis (m). Default 2.0.
    pub far: f32,
}

/// Default image side (pixels). With the hand closed around a 6 cm cube the five
/// cameras see 1,799 hand + object points at 40 × 40 (1,153 at 32 × 32, too close
/// to 1,024 for other objects and poses), in about 0.6 ms per frame with FPS on a
/// loaded core (`docs/benchmarks.md`, "Point cloud").
pub const DEFAULT_RESOLUTION: usize = 40;

/// Default vertical field of view (degrees): at 0.5 m it frames 0.58 m, the
/// table centre and the lift target above it.
pub const DEFAULT_FOV_DEG: f32 = 60.0;

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            position: [0.5, 0.0, 0.05],
            look_at: [0.0, 0.0, 0.05],
            width: DEFAULT_RESOLUTION,
            height: DEFAULT_RESOLUTION,
            fov_y_deg: DEFAULT_FOV_DEG,
            near: 0.01,
            far: 2.0,
        }
    }
}

impl CameraConfig {
    /// A default camera at `position` looking at `look_at` (m).
    pub fn looking_at(position: [f32; 3], look_at: [f32; 3]) -> Self {
        CameraConfig {
            position,
            look_at,
            ..Default::default()
        }
    }

    /// Number of pixels (rays) of one image.
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }
}

/// The cameras whose views are fused into one scene point cloud.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraRig {
    /// The cameras, in fusion order. Default [`CameraRig::unidexgrasp`].
    pub cameras: Vec<CameraConfig>,
}

impl Default for CameraRig {
    fn default() -> Self {
        CameraRig::unidexgrasp()
    }
}

impl CameraRig {
    /// The five cameras of UniDexGrasp++ B.1 "Camera Setup": at (0.5, 0, 0.05),
    /// (-0.5, 0, 0.05), (0, 0.5, 0.05), (0, -0.05, 0.05) and (0, 0, 0.55) m, all
    /// looking at (0, 0, 0.05), with the default resolution and field of view.
    /// (The fourth position is as printed in the paper, 5 cm from the target.)
    pub fn unidexgrasp() -> Self {
        let target = [0.0, 0.0, 0.05];
        let cameras = [
            [0.5, 0.0, 0.05],
            [-0.5, 0.0, 0.05],
            [0.0, 0.5, 0.05],
            [0.0, -0.05, 0.05],
            [0.0, 0.0, 0.55],
        ]
        .map(|p| CameraConfig::looking_at(p, target))
        .to_vec();
        CameraRig { cameras }
    }

    /// The same rig with every camera at `width` × `height` pixels.
    #[must_use]
    pub fn with_resolution(mut self, width: usize, height: usize) -> Self {
        for c in &mut self.cameras {
            c.width = width;
            c.height = height;
        }
        self
    }

    /// The same rig with every camera's vertical field of view set (degrees).
    #[must_use]
    pub fn with_fov_deg(mut self, fov_y_deg: f32) -> Self {
        for c in &mut self.cameras {
            c.fov_y_deg = fov_y_deg;
        }
        self
    }

    /// Total rays per frame.
    pub fn pixels(&self) -> usize {
        self.cameras.iter().map(CameraConfig::pixels).sum()
    }
}

/// A camera's frame and per-pixel ray directions, derived from a [`CameraConfig`].
///
/// Each ray direction has unit component along the optical axis, so a ray's time
/// of impact is the pixel's depth (m along the axis), as a depth camera reports.
#[derive(Clone, Debug)]
pub(crate) struct CameraRays {
    pub config: CameraConfig,
    pub origin: Vector,
    pub forward: Vector,
    pub right: Vector,
    pub up: Vector,
    /// tan(fov_y / 2).
    pub tan_y: f32,
    /// tan(fov_y / 2) × width / height.
    pub tan_x: f32,
    /// Row-major ray directions (row 0 at the top of the image).
    pub dirs: Vec<Vector>,
    /// Per-component reciprocals `1 / dirs[k]`, for the per-pixel box tests.
    pub inv_dirs: Vec<Vector>,
}

impl CameraRays {
    pub fn new(config: &CameraConfig) -> Self {
        let origin = Vector::from(config.position);
        let forward = (Vector::from(config.look_at) - origin).normalize_or(Vector::NEG_Z);
        // Image up is world +z unless the camera looks along z; then it is world +x.
        let hint = if forward.cross(Vector::Z).length() < 1e-4 {
            Vector::X
        } else {
            Vector::Z
        };
        let right = forward.cross(hint).normalize();
        let up = right.cross(forward);
        let tan_y = (0.5 * config.fov_y_deg.to_radians()).tan();
        let (w, h) = (config.width.max(1), config.height.max(1));
        let tan_x = tan_y * w as f32 / h as f32;
        let mut dirs = Vec::with_capacity(w * h);
        for r in 0..h {
            let v = (1.0 - 2.0 * (r as f32 + 0.5) / h as f32) * tan_y;
            for c in 0..w {
                let u = (2.0 * (c as f32 + 0.5) / w as f32 - 1.0) * tan_x;
                dirs.push(forward + u * right + v * up);
            }
        }
        let inv_dirs = dirs.iter().map(|d| Vector::ONE / *d).collect();
        CameraRays {
            config: *config,
            origin,
            forward,
            right,
            up,
            tan_y,
            tan_x,
            dirs,
            inv_dirs,
        }
    }

    /// Continuous pixel coordinates (column, row) of a world point in front of the camera,
    /// or `None` when it is not in front of the near plane.
    pub fn project(&self, p: Vector) -> Option<(f32, f32)> {
        let rel = p - self.origin;
        let z = rel.dot(self.forward);
        if z < self.config.near {
            return None;
        }
        let x = rel.dot(self.right) / (z * self.tan_x);
        let y = rel.dot(self.up) / (z * self.tan_y);
        let (w, h) = (self.config.width as f32, self.config.height as f32);
        Some((0.5 * (x + 1.0) * w, 0.5 * (1.0 - y) * h))
    }
}
