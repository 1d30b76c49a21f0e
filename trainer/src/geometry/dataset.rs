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
///
/// A task's cloud is rendered with the hand at the task's nominal start (`start_offset` ignored),
/// so every jittered start of a task (evaluation, validation) gets the cloud, and so the `z`, its
/// task trained with. The hand's start pose moves what it occludes and which scene points the
/// sampling keeps: rendered from the jittered start, `z` moved by up to 4.4e-3, which the
/// running normaliser of a one-task level (where `z` never varied, variance about 1e-10) turned
/// into ±5, the clip, on the network's 64 geometry inputs.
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
                let nominal = Task {
                    start_offset: [0.0; 6],
                    ..*task
                };
                let (_, cloud) = env.reset_with_point_cloud(
                    nominal,
                    &set.objects[task.object],
                    &vision,
                    scratch,
                );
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
