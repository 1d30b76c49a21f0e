//! P_t and P_{t=0} from the environments, single and batched.

use rayon::prelude::*;

use super::{render_point_cloud, PointCloud, VisionConfig, VisionScratch};
use crate::env::GraspEnv;
use crate::observation::OBS_DIM;
use crate::task::{Task, TaskObject};
use crate::vec_env::VecEnv;

impl GraspEnv {
    /// The scene point cloud P_t of the current state; the noise model (if on) is
    /// seeded by the control step. Right after [`GraspEnv::reset`] this is P_{t=0}.
    pub fn point_cloud(&self, vision: &VisionConfig, scratch: &mut VisionScratch) -> PointCloud {
        let world = self.world().expect("environment used before reset");
        render_point_cloud(world, vision, self.steps() as u64, scratch)
    }

    /// [`GraspEnv::reset`], also returning the first-frame cloud P_{t=0} (the input
    /// of the geometry encoder and of GeoClustering).
    pub fn reset_with_point_cloud(
        &mut self,
        task: Task,
        object: &TaskObject,
        vision: &VisionConfig,
        scratch: &mut VisionScratch,
    ) -> ([f32; OBS_DIM], PointCloud) {
        let obs = self.reset(task, object);
        (obs, self.point_cloud(vision, scratch))
    }
}

impl VecEnv {
    /// P_t of every env, rendered in parallel into `out` (one cloud per env, in env
    /// order). Env i's noise stream is seeded by frame i × 2³² + step, so envs get
    /// independent noise; the result does not depend on the thread count.
    pub fn point_clouds(&self, vision: &VisionConfig, out: &mut Vec<PointCloud>) {
        (0..self.len())
            .into_par_iter()
            .map_init(VisionScratch::default, |scratch, i| {
                let env = self.env(i);
                let world = env.world().expect("environment used before reset");
                let frame = ((i as u64) << 32) | env.steps() as u64;
                render_point_cloud(world, vision, frame, scratch)
            })
            .collect_into_vec(out);
    }
}
