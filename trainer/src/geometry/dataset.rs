//! First-frame object clouds `P_{t=0}` of tasks, rendered by the sim's five cameras.

use std::sync::Arc;

use rayon::prelude::*;
use unidex_sim::hand::HandModel;
use unidex_sim::{EnvConfig, GraspEnv, PointLabel, Task, VisionConfig, VisionScratch};

use crate::tasks::TaskSet;
use crate::{Result, TrainError};

/// The object points of `P_{t=0}` of each task, `points` per task (the first object points of the
/// farthest-point-sampled cloud, which are themselves a farthest-point subsample; repeated cyclically
/// when the cameras see fewer), flat `[tasks · points · 3]` in metres. Rendered in parallel, one env
/// per worker; the result does not depend on the thread count.
pub fn object_clouds(
    env_cfg: &EnvConfig,
    model: Arc<HandModel>,
    set: &TaskSet,
    tasks: &[Task],
    points: usize,
) -> Result<Vec<f32>> {
    let vision = VisionConfig::default();
    let rows: Vec<std::result::Result<Vec<f32>, String>> = tasks
        .par_iter()
        .map_init(
            || {
                (
                    GraspEnv::new(env_cfg.clone(), model.clone()),
                    VisionScratch::default(),
                )
            },
            |(env, scratch), task| {
                let (_, cloud) =
                    env.reset_with_point_cloud(*task, &set.objects[task.object], &vision, scratch);
                let obj: Vec<[f32; 3]> = cloud.points[..cloud.valid]
                    .iter()
                    .zip(&cloud.labels)
                    .filter(|(_, l)| **l == PointLabel::Object)
                    .map(|(p, _)| *p)
                    .collect();
                if obj.is_empty() {
                    return Err(set.objects[task.object].name.clone());
                }
                Ok((0..points).flat_map(|i| obj[i % obj.len()]).collect())
            },
        )
        .collect();
    let mut out = Vec::with_capacity(tasks.len() * points * 3);
    for r in rows {
        out.extend(r.map_err(|name| TrainError::Shape {
            what: "object_clouds",
            message: format!("the cameras see no point of object {name}"),
        })?);
    }
    Ok(out)
}
