//! The evaluation of a vision run's students beside their state teacher, on the teacher run's
//! train / unseen-object / unseen-category splits: every policy on the same episodes, mean action,
//! success at the last step (UniDexGrasp++ sec. 5.1), shown in the layout of Table 1 (vision
//! beside state). `unidex vision` writes it as `R/eval.json` and `R/eval.md`; `unidex eval --run R`
//! recomputes it from the saved students ([`super::saved`]).

use std::path::Path;
use std::sync::Arc;

use faer::Par;
use serde::{Deserialize, Serialize};
use unidex_sim::hand::HandModel;
use unidex_sim::vision::{PointCloud, VisionConfig};

use super::input::VisionInput;
use super::run::VisionRunConfig;
use super::student::VisionActor;
use crate::pipeline::{table1_markdown, GeneralistEval};
use crate::ppo::ActorCritic;
use crate::runner::{EnvRunner, MeanAction};
use crate::tasks::{TaskSet, EVAL_SPLITS};
use crate::train::{eval_markdown, SplitResult, Teacher};
use crate::Result;

/// The rows of a vision run's evaluation: the student's and the teacher's per split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VisionEval {
    /// The vision student (mean action on R_t and P_t).
    pub student: Vec<SplitResult>,
    /// The state teacher (mean action on the full observation), same episodes.
    pub teacher: Vec<SplitResult>,
    /// The student again, its clouds rendered with [`VisionRunConfig::eval_noise`] (same
    /// episodes; absent without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub student_noise: Option<NoisyEval>,
    /// The student after [`VisionRunConfig::finetune`] (same episodes; absent without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finetuned: Option<Vec<SplitResult>>,
    /// Every vision GiGSL cycle's generalist (VG_2, VG_3, …; same episodes; empty without it).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gigsl: Vec<NamedRows>,
}

/// A named policy's rows per split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NamedRows {
    /// E.g. `VG_2`.
    pub name: String,
    /// Its rows.
    pub splits: Vec<SplitResult>,
}

/// The student's evaluation under another depth-noise model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoisyEval {
    /// The noise model the clouds were rendered with.
    pub noise: unidex_sim::vision::NoiseConfig,
    /// The student's rows.
    pub splits: Vec<SplitResult>,
}

/// The students of one vision run to evaluate.
pub struct Students<'a> {
    /// VG_1, the distilled student.
    pub student: &'a mut VisionActor,
    /// VG_1 after the PPO fine-tuning with the backbone frozen, if the run made one.
    pub finetuned: Option<&'a mut VisionActor>,
    /// The vision GiGSL generalists (`VG_2`, …), in order.
    pub generalists: Vec<(String, &'a mut VisionActor)>,
}

/// The student's clipped mean action on R_t and the cloud rendered from every env.
pub fn student_actions(
    student: &mut VisionActor,
    render: &VisionConfig,
    envs: &unidex_sim::VecEnv,
    obs: &[f32],
    actions: &mut [f32],
    par: Par,
) {
    let mut clouds: Vec<PointCloud> = Vec::new();
    envs.point_clouds(render, &mut clouds);
    let inputs = VisionInput::from_observations(obs, clouds);
    actions.copy_from_slice(&student.mean_action(&inputs, par));
}

/// Evaluates `students` and the state `teacher` (the policy of `tdir`, whose frozen encoder gives
/// a geometry-aware teacher its z) on the splits of `tdir`'s config, every policy on the same
/// episodes; the student also with [`VisionRunConfig::eval_noise`] when set. `train_set` is the
/// teacher run's training set (with its z), `source` names the teacher's config in errors.
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate_students(
    cfg: &VisionRunConfig,
    tdir: &mut Teacher,
    teacher: &mut ActorCritic,
    train_set: &TaskSet,
    model: Arc<HandModel>,
    source: &str,
    students: Students,
    par: Par,
) -> Result<VisionEval> {
    let Students {
        student,
        mut finetuned,
        mut generalists,
    } = students;
    let tcfg = tdir.cfg.clone();
    let n = tcfg.eval_envs();
    let mut eval = VisionEval {
        student: Vec::new(),
        teacher: Vec::new(),
        student_noise: cfg.eval_noise.map(|noise| NoisyEval {
            noise,
            splits: Vec::new(),
        }),
        finetuned: finetuned.as_ref().map(|_| Vec::new()),
        gigsl: generalists
            .iter()
            .map(|(name, _)| NamedRows {
                name: name.clone(),
                splits: Vec::new(),
            })
            .collect(),
    };
    let render = &cfg.render;
    for split in EVAL_SPLITS {
        let set = tcfg.tasks.eval_set(split, train_set, source)?;
        let set = tdir.with_features(set, model.clone(), par)?;
        let mut r = EnvRunner::new(n.min(set.tasks.len()), &tcfg.env, model.clone());
        let mut rows_of = |s: &mut VisionActor, render: &VisionConfig| -> Result<SplitResult> {
            let st = r.evaluate_with(&set, &mut |envs, obs, _, actions| {
                student_actions(s, render, envs, obs, actions, par);
                Ok(())
            })?;
            Ok(SplitResult::of(split, &st))
        };
        eval.student.push(rows_of(&mut *student, render)?);
        if let Some(noisy) = eval.student_noise.as_mut() {
            let noisy_render = VisionConfig {
                noise: noisy.noise,
                ..render.clone()
            };
            noisy.splits.push(rows_of(&mut *student, &noisy_render)?);
        }
        if let (Some(ft), Some(rows)) = (finetuned.as_deref_mut(), eval.finetuned.as_mut()) {
            rows.push(rows_of(ft, render)?);
        }
        for ((_, g), rows) in generalists.iter_mut().zip(eval.gigsl.iter_mut()) {
            rows.splits.push(rows_of(g, render)?);
        }
        let st = r.evaluate(&mut MeanAction { ac: teacher, par }, &set)?;
        eval.teacher.push(SplitResult::of(split, &st));
    }
    Ok(eval)
}

/// The policies of `eval` as rows of Table 1: the state teacher first, then every vision policy
/// (VG_1, with noisy clouds, fine-tuned, VG_2, …), each with what made it.
pub fn table1_rows(
    eval: &VisionEval,
    cfg: &VisionRunConfig,
    teacher: &Path,
) -> Vec<GeneralistEval> {
    let row = |name: &str, stage: String, splits: &[SplitResult]| GeneralistEval {
        name: name.into(),
        stage,
        splits: splits.to_vec(),
    };
    let mut rows = vec![
        row(
            "state teacher",
            format!("`{}`", teacher.display()),
            &eval.teacher,
        ),
        row(
            "VG_1 (vision)",
            format!("cross-modal DAgger, eq. 1 ({} updates)", cfg.updates),
            &eval.student,
        ),
    ];
    if let Some(n) = &eval.student_noise {
        rows.push(row(
            "VG_1, noisy clouds",
            format!(
                "depth noise σ = {} m, dropout {}",
                n.noise.depth_sigma, n.noise.dropout
            ),
            &n.splits,
        ));
    }
    if let Some(ft) = &eval.finetuned {
        rows.push(row(
            "VG_1 fine-tuned",
            format!(
                "PPO, backbone frozen ({} iterations)",
                cfg.finetune.iterations
            ),
            ft,
        ));
    }
    for (k, g) in eval.gigsl.iter().enumerate() {
        rows.push(row(
            &g.name,
            format!(
                "vision GiGSL cycle {}, backbone frozen in the specialists",
                k + 1
            ),
            &g.splits,
        ));
    }
    rows
}

/// `R/eval.md` of a vision run: the Table 1 layout of every policy, then each policy's table with
/// its sticky successes.
pub fn vision_eval_markdown(eval: &VisionEval, cfg: &VisionRunConfig, teacher: &Path) -> String {
    let mut md = format!(
        "# Success rates, vision beside state (layout of Table 1)\n\n{}\n",
        table1_markdown(&table1_rows(eval, cfg, teacher), usize::MAX)
    );
    md.push_str(&format!(
        "## Vision student (R_t and P_t)\n\n{}\n## State teacher ({})\n\n{}",
        eval_markdown(&eval.student),
        teacher.display(),
        eval_markdown(&eval.teacher)
    ));
    if let Some(n) = &eval.student_noise {
        md.push_str(&format!(
            "\n## Vision student, clouds with depth noise σ = {} m and dropout {} (seed {})\n\n{}",
            n.noise.depth_sigma,
            n.noise.dropout,
            n.noise.seed,
            eval_markdown(&n.splits)
        ));
    }
    if let Some(rows) = &eval.finetuned {
        md.push_str(&format!(
            "\n## Vision student fine-tuned by PPO, backbone frozen ({} iterations)\n\n{}",
            cfg.finetune.iterations,
            eval_markdown(rows)
        ));
    }
    for g in &eval.gigsl {
        md.push_str(&format!(
            "\n## Vision GiGSL generalist {} (specialists fine-tuned by PPO, backbone frozen)\n\n{}",
            g.name,
            eval_markdown(&g.splits)
        ));
    }
    md
}
