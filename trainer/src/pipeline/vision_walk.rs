//! The vision stages after the state ones (`[pipeline.vision]`; UniDexGrasp++ Algorithm 3 lines
//! 12-19), in order:
//!
//! ```text
//! vision-distill                VG_1: cross-modal DAgger (eq. 1) from the run's state policy
//! eval-vg1                      VG_1 on the three splits
//! vgigsl1-specialist-00 … -NN   VG_1 cloned per GeoCluster, PPO with the backbone frozen (parallel)
//! vgigsl1-distill               VG_2 by the same DAgger, each state labelled by its cluster's specialist
//! eval-vg2, vgigsl2-…           … until a cycle gains less than gigsl.saturation, or gigsl.cycles ran
//! ```

use std::path::{Path, PathBuf};

use unidex_sim::objects::Split;

use super::driver::{job, Driver, Exit, Flow};
use super::publish::GeneralistEval;
use super::stage_env::Shared;
use super::vision_config::VisionStagesConfig;
use super::vision_stage::{self, VisionDistill, VisionTeacherDirs};
use super::{StageResult, VisionStep};
use crate::tasks::split_name;
use crate::TrainError;

/// Evaluates the vision generalist `VG_i` of stage folder `dir` (made by stage `from`).
fn evaluate(
    d: &mut Driver,
    shared: &Shared,
    i: usize,
    dir: &Path,
    from: &str,
) -> Flow<GeneralistEval> {
    let rec = d.stage(
        shared,
        &format!("eval-vg{i}"),
        job(|env, par| vision_stage::evaluate(env, dir, par)),
    )?;
    match rec.result {
        StageResult::Vision(r) if r.step == VisionStep::Eval => Ok(GeneralistEval {
            name: format!("VG_{i}"),
            stage: from.into(),
            splits: r.splits,
        }),
        _ => Err(Exit::Error(TrainError::RunDir {
            path: d.dir(&rec.name),
            message: "is not a vision evaluation".into(),
        })),
    }
}

fn train_success(g: &GeneralistEval) -> f64 {
    g.splits
        .iter()
        .find(|s| s.split == split_name(Split::Train))
        .map_or(0.0, |s| s.success_rate)
}

/// Runs (or skips, where done) the vision stages: VG_1 from the state policy of checkpoint folder
/// `teacher`, then the vision GiGSL cycles on the clusters `members` (`(cluster, its training
/// tasks)`, non-empty ones) of `assignment` among `n_clusters`. Returns every vision
/// generalist's evaluation, `VG_1` first.
pub(crate) fn walk(
    d: &mut Driver,
    shared: &Shared,
    v: &VisionStagesConfig,
    teacher: &Path,
    members: &[(usize, Vec<usize>)],
    assignment: &[usize],
    n_clusters: usize,
) -> Flow<Vec<GeneralistEval>> {
    let rec = d.stage(
        shared,
        "vision-distill",
        job(|env, par| {
            let spec = VisionDistill {
                init: None,
                teacher: VisionTeacherDirs::State(teacher),
                updates: v.updates,
            };
            vision_stage::distill(env, &spec, par)
        }),
    )?;
    let mut vg: PathBuf = d.dir(&rec.name);
    let mut generalists = vec![evaluate(d, shared, 1, &vg, &rec.name)?];
    for i in 1..=v.gigsl.cycles {
        let from: &Path = &vg;
        let jobs = members
            .iter()
            .map(|(j, tasks)| {
                let work = job(move |env, par| vision_stage::specialist(env, from, tasks, par));
                (format!("vgigsl{i}-specialist-{j:02}"), work)
            })
            .collect();
        let specialists = d.batch(shared, jobs)?;
        let mut dirs: Vec<Option<PathBuf>> = vec![None; n_clusters];
        for ((j, _), rec) in members.iter().zip(&specialists) {
            dirs[*j] = Some(d.dir(&rec.name));
        }
        let rec = d.stage(
            shared,
            &format!("vgigsl{i}-distill"),
            job(|env, par| {
                let spec = VisionDistill {
                    init: Some(from),
                    teacher: VisionTeacherDirs::Specialists {
                        dirs: &dirs,
                        assignment,
                    },
                    updates: v.gigsl.distill_updates,
                };
                vision_stage::distill(env, &spec, par)
            }),
        )?;
        vg = d.dir(&rec.name);
        let g = evaluate(d, shared, i + 1, &vg, &rec.name)?;
        let gain = train_success(&g) - train_success(&generalists[i - 1]);
        generalists.push(g);
        if gain < v.gigsl.saturation {
            d.message(&format!(
                "vision GiGSL: cycle {i} gained {:.1} points on train (< {:.1}), stopping",
                100.0 * gain,
                100.0 * v.gigsl.saturation
            ));
            break;
        }
    }
    Ok(generalists)
}
