//! What the vision student may see: the robot state R_t and the labelled point cloud P_t, nothing else.

use serde::{Deserialize, Serialize};
use unidex_sim::observation::layout;
use unidex_sim::vision::{PointCloud, PointLabel};

use crate::nn::Tensor;

/// Width of the robot state R_t (UniDexGrasp++ Table 4: joints, fingertips, root, previous action).
pub const ROBOT_DIM: usize = layout::ROBOT.end - layout::ROBOT.start;

/// Channels of every point fed to a PointNet: `[x, y, z, present]`, positions (world frame) times
/// [`PointSetConfig::position_scale`], `present` 1 for a seen point and 0 for the placeholder of an
/// empty segment.
pub const POINT_CHANNELS: usize = 4;

/// One env's input to the vision student (appendix B.2: `S^V_t = (R_t, P_t)`).
///
/// This type is the student's whole view of the world: it holds the robot state (the observation's
/// [`layout::ROBOT`] slice, which has no object quantity) and the rendered cloud. It has no field
/// for the object pose or velocity, the geometry feature `z` or the teacher's observation, so no
/// code path can hand them to the student.
#[derive(Clone, Debug, PartialEq)]
pub struct VisionInput {
    /// R_t, [`ROBOT_DIM`] values.
    pub robot: Vec<f32>,
    /// P_t: the fused, farthest-point-sampled, labelled scene cloud.
    pub cloud: PointCloud,
}

impl VisionInput {
    /// The student's input from a full observation row and a rendered cloud: keeps R_t only.
    pub fn from_observation(obs: &[f32], cloud: PointCloud) -> Self {
        VisionInput {
            robot: obs[layout::ROBOT].to_vec(),
            cloud,
        }
    }

    /// One input per env from the envs' observation rows (`[n, OBS_DIM]`) and their rendered
    /// clouds, in env order.
    pub fn from_observations(
        obs: &[f32],
        clouds: impl IntoIterator<Item = PointCloud>,
    ) -> Vec<Self> {
        obs.chunks_exact(unidex_sim::observation::OBS_DIM)
            .zip(clouds)
            .map(|(o, c)| VisionInput::from_observation(o, c))
            .collect()
    }
}

/// How many points of each segment the three PointNets read (appendix B.2: separate PointNets for
/// the robot points, the object points and the whole cloud).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointSetConfig {
    /// Hand points. Default 128.
    pub robot_points: usize,
    /// Object points. Default 128.
    pub object_points: usize,
    /// Points of the whole cloud. Default 256.
    pub scene_points: usize,
    /// Factor on the positions (1/m), so a 10 cm workspace spans about one unit. Default 10.
    pub position_scale: f32,
}

impl Default for PointSetConfig {
    fn default() -> Self {
        PointSetConfig {
            robot_points: 128,
            object_points: 128,
            scene_points: 256,
            position_scale: 10.0,
        }
    }
}

/// A batch of student inputs in the layout of the networks: per sample, fixed-size point sets in
/// rows `[b·n, (b + 1)·n)` of each tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct VisionBatch {
    /// R_t, `[batch, ROBOT_DIM]` (raw; the student normalises it).
    pub robot: Tensor,
    /// `[batch · robot_points, POINT_CHANNELS]`.
    pub robot_points: Tensor,
    /// `[batch · object_points, POINT_CHANNELS]`.
    pub object_points: Tensor,
    /// `[batch · scene_points, POINT_CHANNELS]`.
    pub scene_points: Tensor,
}

/// Writes the first `n` points of `cloud` whose label passes `keep` (in farthest-point pick order,
/// so any prefix is spread over the segment) into `out`, repeating them cyclically when the segment
/// has fewer, or `n` placeholder points (zero, `present` 0) when it has none. A max over the set is
/// unchanged by the repeats, so a PointNet sees the segment as it is.
fn fill_segment(
    cloud: &PointCloud,
    keep: impl Fn(PointLabel) -> bool,
    n: usize,
    scale: f32,
    out: &mut [f32],
) {
    let seen = cloud.valid.min(cloud.points.len());
    let picked: Vec<usize> = (0..seen)
        .filter(|&i| keep(cloud.labels[i]))
        .take(n)
        .collect();
    for (k, row) in out.chunks_exact_mut(POINT_CHANNELS).take(n).enumerate() {
        match picked.get(k % picked.len().max(1)) {
            Some(&i) => {
                let p = cloud.points[i];
                row.copy_from_slice(&[p[0] * scale, p[1] * scale, p[2] * scale, 1.0]);
            }
            _ => row.fill(0.0),
        }
    }
}

impl VisionBatch {
    /// Packs `inputs` for the networks. Panics if an input's robot state is not [`ROBOT_DIM`] wide
    /// (inputs are built by [`VisionInput::from_observation`]).
    pub fn new(inputs: &[VisionInput], cfg: &PointSetConfig) -> Self {
        let b = inputs.len();
        let mut robot = Tensor::zeros(b, ROBOT_DIM);
        let mut rp = Tensor::zeros(b * cfg.robot_points, POINT_CHANNELS);
        let mut op = Tensor::zeros(b * cfg.object_points, POINT_CHANNELS);
        let mut sp = Tensor::zeros(b * cfg.scene_points, POINT_CHANNELS);
        let s = cfg.position_scale;
        for (i, inp) in inputs.iter().enumerate() {
            assert_eq!(inp.robot.len(), ROBOT_DIM, "VisionInput: robot state width");
            robot.row_mut(i).copy_from_slice(&inp.robot);
            let span = |n: usize| i * n * POINT_CHANNELS..(i + 1) * n * POINT_CHANNELS;
            let hand = |l| l == PointLabel::Hand;
            let object = |l| l == PointLabel::Object;
            let out = &mut rp.as_mut_slice()[span(cfg.robot_points)];
            fill_segment(&inp.cloud, hand, cfg.robot_points, s, out);
            let out = &mut op.as_mut_slice()[span(cfg.object_points)];
            fill_segment(&inp.cloud, object, cfg.object_points, s, out);
            let out = &mut sp.as_mut_slice()[span(cfg.scene_points)];
            fill_segment(&inp.cloud, |_| true, cfg.scene_points, s, out);
        }
        VisionBatch {
            robot,
            robot_points: rp,
            object_points: op,
            scene_points: sp,
        }
    }

    /// Samples in the batch.
    pub fn len(&self) -> usize {
        self.robot.rows()
    }

    /// True for an empty batch.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(labels: &[PointLabel], valid: usize, n: usize) -> PointCloud {
        let points = (0..n)
            .map(|i| {
                let j = i % valid.max(1);
                [j as f32 * 0.01, 0.02, 0.03]
            })
            .collect();
        let labels = (0..n).map(|i| labels[i % valid.max(1)]).collect();
        PointCloud {
            points,
            labels,
            valid,
        }
    }

    #[test]
    fn segments_take_their_points_in_pick_order_and_repeat_when_short() {
        use PointLabel::{Hand, Object};
        let c = cloud(&[Hand, Object, Hand, Hand, Object], 5, 8);
        let cfg = PointSetConfig {
            robot_points: 4,
            object_points: 3,
            scene_points: 6,
            position_scale: 10.0,
        };
        let robot = vec![0.5; ROBOT_DIM];
        let b = VisionBatch::new(&[VisionInput { robot, cloud: c }], &cfg);
        let xs = |t: &Tensor| {
            (0..t.rows())
                .map(|r| (t.get(r, 0) * 1e4).round() / 1e4)
                .collect::<Vec<f32>>()
        };
        // Hand points are entries 0, 2, 3 (x = 0, 0.2, 0.3 after scaling), then repeated.
        assert_eq!(xs(&b.robot_points), vec![0.0, 0.2, 0.3, 0.0]);
        assert_eq!(xs(&b.object_points), vec![0.1, 0.4, 0.1]);
        // The whole cloud: only the 5 valid points, never the padding, then repeated.
        assert_eq!(xs(&b.scene_points), vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.0]);
        assert!(b.scene_points.as_slice().chunks(4).all(|p| p[3] == 1.0));
        assert_eq!(b.robot.row(0), &[0.5; ROBOT_DIM][..]);
    }

    #[test]
    fn an_unseen_segment_is_a_placeholder() {
        let c = cloud(&[PointLabel::Hand; 3], 3, 4);
        let b = VisionBatch::new(
            &[VisionInput {
                robot: vec![0.0; ROBOT_DIM],
                cloud: c,
            }],
            &PointSetConfig::default(),
        );
        assert!(b.object_points.as_slice().iter().all(|&v| v == 0.0));
        let empty = VisionBatch::new(
            &[VisionInput {
                robot: vec![0.0; ROBOT_DIM],
                cloud: PointCloud::empty(16),
            }],
            &PointSetConfig::default(),
        );
        assert!(empty.scene_points.as_slice().iter().all(|&v| v == 0.0));
    }

    #[test]
    fn the_input_keeps_the_robot_state_only() {
        let obs: Vec<f32> = (0..unidex_sim::observation::OBS_DIM)
            .map(|i| i as f32)
            .collect();
        let inp = VisionInput::from_observation(&obs, PointCloud::empty(4));
        assert_eq!(inp.robot.len(), ROBOT_DIM);
        assert_eq!(inp.robot, obs[layout::ROBOT].to_vec());
        const { assert!(layout::ROBOT.end <= layout::OBJECT.start) };
    }
}
