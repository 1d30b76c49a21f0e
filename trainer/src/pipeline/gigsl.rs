//! The state-based pipeline of UniDexGrasp++, Algorithm 3 lines 1–11, top to bottom: geometry
//! (the frozen encoder and `z`), clustering, the curriculum that trains `SG_1`, then GiGSL cycles —
//! clone the generalist into one specialist per cluster, fine-tune each on the tasks assigned to its
//! cluster online, distil them into the next generalist, evaluate — until the generalist's success
//! saturates or `gigsl_iterations` cycles have run; then, with `[pipeline.vision]`, the vision
//! student of the run's policy and vision GiGSL (lines 12-19, vision_walk.rs).

use std::path::{Path, PathBuf};

use unidex_sim::objects::Split;

use super::driver::{job, Driver, Exit, Flow};
use super::geometry_stage::{self, GEOMETRY_STAGE};
use super::level_rule::LevelRule;
use super::ppo_stage::{self, PpoStage};
use super::publish::GeneralistEval;
use super::stage_env::Shared;
use super::{clustering_stage, curriculum_stage, distill_stage, eval_stage, StageResult};
use crate::curriculum::saturated;
use crate::tasks::split_name;
use crate::TrainError;

/// Where a complete walk ended.
pub(crate) struct Walked {
    /// The chosen generalist's checkpoint folder: the run's policy.
    pub policy: PathBuf,
    /// Every generalist's evaluation, `SG_1` first.
    pub generalists: Vec<GeneralistEval>,
    /// The index in `generalists` of the run's policy: the last generalist, or the one before it
    /// when the last GiGSL cycle lowered the train success.
    pub chosen: usize,
    /// Why GiGSL stopped.
    pub stop_reason: String,
    /// Every vision generalist's evaluation (`[pipeline.vision]`), `VG_1` first; empty without.
    pub vision: Vec<GeneralistEval>,
}

fn internal(d: &Driver, message: String) -> Exit {
    Exit::Error(TrainError::RunDir {
        path: d.root.clone(),
        message,
    })
}

/// The train-split success of a generalist.
fn train_success(g: &GeneralistEval) -> f64 {
    g.splits
        .iter()
        .find(|s| s.split == split_name(Split::Train))
        .map_or(0.0, |s| s.success_rate)
}

/// Evaluates generalist `SG_i` (the policy of checkpoint folder `policy`, made by stage `from`).
fn evaluate(
    d: &mut Driver,
    shared: &Shared,
    i: usize,
    policy: &Path,
    from: &str,
) -> Flow<GeneralistEval> {
    let label = format!("eval-sg{i}");
    let rec = d.stage(
        shared,
        &label,
        job(|env, par| eval_stage::run(env, policy, par)),
    )?;
    let StageResult::Eval { splits } = rec.result else {
        return Err(internal(d, format!("{} is not an evaluation", rec.name)));
    };
    Ok(GeneralistEval {
        name: format!("SG_{i}"),
        stage: from.into(),
        splits,
    })
}

/// The label of cycle `i`'s specialist for cluster `j`.
fn specialist_label(i: usize, j: usize) -> String {
    format!("gigsl{i}-specialist-{j:02}")
}

/// True for the folder name (or label) of a specialist stage ([`specialist_label`]).
pub(crate) fn is_specialist(name: &str) -> bool {
    name.contains("-specialist-")
}

/// The index of the run's policy among the generalists' train successes: the best, the later one
/// on ties (so a last cycle that made the generalist worse does not replace the one before).
fn best(success: &[f64]) -> usize {
    (0..success.len())
        .max_by(|&a, &b| success[a].total_cmp(&success[b]).then(a.cmp(&b)))
        .expect("SG_1 at least")
}

/// Runs (or skips, where done) every stage in order.
pub(crate) fn walk(d: &mut Driver, base: &Shared) -> Flow<Walked> {
    let p = base.cfg.pipeline.clone().expect("a pipeline run");
    let n = base.train.tasks.len();

    // The frozen point-cloud encoder and every training task's z (sec. 4.2).
    let geometry = d.stage(base, "geometry", job(geometry_stage::run))?;
    if geometry.name != GEOMETRY_STAGE {
        return Err(internal(d, format!("the first stage is {}", geometry.name)));
    }
    let mut shared = base.clone();
    shared.train.features = Some(geometry_stage::load_features(&d.dir(&geometry.name), n)?);
    let shared = &shared;

    // GeoClustering (Algorithm 1) or a Table 9 baseline, with every task's online assignment.
    let clustering = d.stage(
        shared,
        "clustering",
        job(|env, _| clustering_stage::run(env)),
    )?;
    let assignment = clustering_stage::load_assignment(&d.dir(&clustering.name), n, p.n_clusters)?;

    // Line 1: the curriculum's task sets.
    let curriculum = d.stage(
        shared,
        "curriculum",
        job(|env, _| curriculum_stage::run(env)),
    )?;
    let levels = curriculum_stage::load_levels(&d.dir(&curriculum.name), n)?;

    // Line 2: curriculum learning gives SG_1; every level starts from the previous level's weights.
    let rule = LevelRule {
        min_iterations: p.level_min_iterations,
        window: p.level_window,
        threshold: p.level_saturation,
        floor: p.level_success_floor,
    };
    let carry = p.level_carry_optimizer;
    let mut policy: Option<(PathBuf, String)> = None;
    for (l, tasks) in levels.iter().enumerate() {
        let init = policy.as_ref().map(|(dir, _)| dir.clone());
        let level_iterations = match (l, p.first_level_iterations) {
            (0, first) if first > 0 => first,
            _ => p.level_iterations,
        };
        let rec = d.stage(
            shared,
            &format!("level-{l}"),
            job(move |env, par| {
                let spec = PpoStage {
                    tasks,
                    init: init.as_deref(),
                    carry_optimizer: carry,
                    iterations: level_iterations,
                    rule: Some(rule),
                };
                ppo_stage::run(env, &spec, par)
            }),
        )?;
        policy = Some((d.checkpoint(&rec)?, rec.name));
    }
    let (mut sg, sg_stage) = policy.expect("at least one level");
    let mut generalists = vec![evaluate(d, shared, 1, &sg, &sg_stage)?];
    let mut policies = vec![sg.clone()];

    // Lines 3–11: GiGSL.
    let mut stop_reason = match p.gigsl_iterations {
        0 => "GiGSL disabled (gigsl_iterations = 0)".to_string(),
        k => format!("gigsl_iterations = {k} cycles run"),
    };
    let members: Vec<(usize, Vec<usize>)> = (0..p.n_clusters)
        .map(|j| {
            (
                j,
                (0..n).filter(|&t| assignment[t] == j).collect::<Vec<_>>(),
            )
        })
        .filter(|(_, tasks)| !tasks.is_empty())
        .collect();
    let specialist_iterations = p.specialist_iterations;
    for i in 1..=p.gigsl_iterations {
        // Lines 4–6: clone SG_i into one specialist per cluster; each fine-tunes with PPO on the
        // tasks assigned to its cluster, as an independent stage.
        let from: &Path = &sg;
        let jobs = members
            .iter()
            .map(|(j, tasks)| {
                let work = job(move |env, par| {
                    let spec = PpoStage {
                        tasks,
                        init: Some(from),
                        carry_optimizer: false,
                        iterations: specialist_iterations,
                        rule: None,
                    };
                    ppo_stage::run(env, &spec, par)
                });
                (specialist_label(i, *j), work)
            })
            .collect();
        let specialists = d.batch(shared, jobs)?;
        let teachers = members
            .iter()
            .zip(&specialists)
            .map(|((j, _), rec)| Ok((*j, d.checkpoint(rec)?)))
            .collect::<crate::Result<Vec<_>>>()?;

        // Line 9: DAgger-based distillation with a critic (eq. 1) into SG_{i+1}; every task is
        // labelled by the specialist of its cluster.
        let rec = d.stage(
            shared,
            &format!("gigsl{i}-distill"),
            job(|env, par| {
                let spec = distill_stage::DistillStage {
                    init: &sg,
                    teachers: &teachers,
                    assignment: &assignment,
                };
                distill_stage::run(env, &spec, par)
            }),
        )?;
        sg = d.checkpoint(&rec)?;
        let g = evaluate(d, shared, i + 1, &sg, &rec.name)?;
        let (before, after) = (train_success(&generalists[i - 1]), train_success(&g));
        generalists.push(g);
        // Stop when the generalist's success saturates (appendix A.1; Table 5's threshold); a
        // cycle that lowered it does not replace the generalist before it.
        policies.push(sg.clone());
        if saturated(&[before, after], p.gigsl_saturation) {
            stop_reason = format!(
                "saturated after {i} cycles: train success SG_{i} {:.1}% → SG_{} {:.1}%",
                100.0 * before,
                i + 1,
                100.0 * after
            );
            break;
        }
    }
    let success: Vec<f64> = generalists.iter().map(train_success).collect();
    let chosen = best(&success);
    if chosen + 1 < generalists.len() {
        stop_reason.push_str(&format!(
            "; {} has the best train success and is the policy",
            generalists[chosen].name
        ));
    }
    d.message(&format!("pipeline: {stop_reason}"));
    // Lines 12-19: the vision student of the run's policy and vision GiGSL.
    let vision = match &p.vision {
        Some(v) => super::vision_walk::walk(
            d,
            shared,
            v,
            &policies[chosen],
            &members,
            &assignment,
            p.n_clusters,
        )?,
        None => Vec::new(),
    };
    Ok(Walked {
        policy: policies.swap_remove(chosen),
        generalists,
        chosen,
        stop_reason,
        vision,
    })
}

#[cfg(test)]
mod tests {
    use super::best;

    #[test]
    fn the_policy_is_the_generalist_with_the_best_train_success_the_later_on_ties() {
        assert_eq!(best(&[0.46]), 0);
        assert_eq!(best(&[0.46, 0.52]), 1);
        // The last cycle made it worse: SG_2 stays the policy.
        assert_eq!(best(&[0.46, 0.52, 0.42]), 1);
        // Ties go to the later generalist (the tiny runs' 0% everywhere publish the last).
        assert_eq!(best(&[0.0, 0.0, 0.0]), 2);
        assert_eq!(best(&[0.5, 0.4, 0.5]), 2);
    }
}
