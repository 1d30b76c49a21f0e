//! UniDexGrasp++ Table 6 (the curriculum ablation, appendix) gathered from finished pipeline runs of
//! several seeds: each arm's generalists with their env steps, one line per seed, and the seeds'
//! episodes pooled.
//!
//! An arm is a pipeline run whose curriculum is `none`, `ocl` or `geo`; its evaluation stages
//! (`*-eval-sg1`, `*-eval-sg2`, … in the manifest) give the rows: the first evaluation of every arm
//! is its `SG_1` (the "No Curriculum", "OCL" and "GeoCurriculum" rows), the last evaluation of a
//! `geo` arm with a GiGSL cycle is the "+ GiGSL" row. A row's env steps are those of every PPO and
//! distillation stage before its evaluation, summed (the specialists of a cycle included). A run
//! that has not reached an evaluation yet is listed as not finished, with the env steps of its
//! finished stages, so a table made mid-ablation says what it lacks.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::config::CurriculumChoice;
use super::manifest::{Manifest, StageResult};
use crate::tasks::split_name;
use crate::train::SplitResult;
use crate::{Result, TrainError};
use unidex_sim::objects::Split;

/// One run of the ablation: its arm, its seed and its folder.
#[derive(Clone, Debug, PartialEq)]
pub struct AblationRun {
    /// The curriculum of the run (its config's `pipeline.curriculum`).
    pub arm: CurriculumChoice,
    /// The seed it ran with (a label: the table groups by it).
    pub seed: u64,
    /// `RUN_DIR` of the pipeline run.
    pub dir: PathBuf,
}

/// A generalist's evaluation with the env steps that made it.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalAt {
    /// The evaluation stage's folder name.
    pub stage: String,
    /// Control steps of every PPO and distillation stage before it.
    pub env_steps: u64,
    /// Its splits (train, unseen objects, unseen categories).
    pub splits: Vec<SplitResult>,
}

/// What a run's manifest holds for the table.
#[derive(Clone, Debug, PartialEq)]
pub struct RunProgress {
    /// Each evaluation stage in stage order.
    pub evals: Vec<EvalAt>,
    /// Control steps of all its finished PPO and distillation stages.
    pub env_steps: u64,
    /// Finished stages.
    pub stages: usize,
}

/// Reads the evaluations of the pipeline run in `root` (its `pipeline.json`).
pub fn run_progress(root: &Path) -> Result<RunProgress> {
    let manifest = Manifest::load(root)?.ok_or_else(|| TrainError::RunDir {
        path: Manifest::path(root),
        message: "no pipeline manifest: not a pipeline run, or not started".into(),
    })?;
    let mut progress = RunProgress {
        evals: Vec::new(),
        env_steps: 0,
        stages: manifest.stages.len(),
    };
    for stage in &manifest.stages {
        match &stage.result {
            StageResult::Ppo(r) => progress.env_steps += r.env_steps,
            StageResult::Distill(r) => progress.env_steps += r.env_steps,
            StageResult::Eval { splits } => progress.evals.push(EvalAt {
                stage: stage.name.clone(),
                env_steps: progress.env_steps,
                splits: splits.clone(),
            }),
            _ => {}
        }
    }
    Ok(progress)
}

/// Table 6's rows, in the paper's order.
const ROWS: [(&str, CurriculumChoice, bool); 4] = [
    ("No Curriculum", CurriculumChoice::None, false),
    ("OCL", CurriculumChoice::Ocl, false),
    ("GeoCurriculum", CurriculumChoice::Geo, false),
    ("GeoCurriculum + GiGSL", CurriculumChoice::Geo, true),
];

const SPLITS: [Split; 3] = [
    Split::Train,
    Split::TestSeenCategory,
    Split::TestUnseenCategory,
];

/// Successes and episodes of `split` in `splits` (zero episodes when the split was not evaluated).
fn counts(splits: &[SplitResult], split: Split) -> (usize, usize) {
    splits
        .iter()
        .find(|s| s.split == split_name(split))
        .map_or((0, 0), |s| (s.successes, s.episodes))
}

fn cell((k, n): (usize, usize)) -> String {
    if n == 0 {
        "—".into()
    } else {
        format!("{:.1}% ({k}/{n})", 100.0 * k as f64 / n as f64)
    }
}

fn millions(steps: u64) -> String {
    format!("{:.2} M", steps as f64 / 1e6)
}

/// The evaluation of `run` that stands in the row (`gigsl`: the "+ GiGSL" row): the first one, or
/// for "+ GiGSL" the last one after the first (`None` when the run has not made it).
fn row_eval(progress: &RunProgress, gigsl: bool) -> Option<&EvalAt> {
    if gigsl {
        progress.evals.iter().skip(1).last()
    } else {
        progress.evals.first()
    }
}

/// Table 6 as markdown: for each row, one line per seed (env steps, then each split's success with
/// its counts) and, where more than one seed made the row, a pooled line (the seeds' successes and
/// episodes summed, env steps averaged). Runs that have not made a row are listed under it as not
/// finished; rows no run belongs to are listed as not run.
pub fn ablation_table_markdown(runs: &[AblationRun]) -> Result<String> {
    let progress = runs
        .iter()
        .map(|r| run_progress(&r.dir))
        .collect::<Result<Vec<_>>>()?;
    let seeds: BTreeSet<u64> = runs.iter().map(|r| r.seed).collect();
    let mut md = String::from(
        "# Table 6 with PPO: the curriculum ablation (mean action, last step)\n\n\
         | row | seed | env steps | train | unseen objects (seen categories) | unseen categories |\n\
         |---|---|---:|---:|---:|---:|\n",
    );
    for (name, arm, gigsl) in ROWS {
        let mut pooled = [(0usize, 0usize); 3];
        let mut pooled_steps = 0u64;
        let mut made = 0usize;
        let mut listed = false;
        for seed in &seeds {
            for (run, p) in runs.iter().zip(&progress) {
                if run.arm != arm || run.seed != *seed {
                    continue;
                }
                listed = true;
                match row_eval(p, gigsl) {
                    Some(e) => {
                        made += 1;
                        pooled_steps += e.env_steps;
                        let cells: Vec<String> = SPLITS
                            .iter()
                            .zip(pooled.iter_mut())
                            .map(|(&s, acc)| {
                                let (k, n) = counts(&e.splits, s);
                                acc.0 += k;
                                acc.1 += n;
                                cell((k, n))
                            })
                            .collect();
                        md.push_str(&format!(
                            "| {name} | {seed} | {} | {} |\n",
                            millions(e.env_steps),
                            cells.join(" | ")
                        ));
                    }
                    None => md.push_str(&format!(
                        "| {name} | {seed} | {} so far | not finished ({} stages done, `{}`) | | |\n",
                        millions(p.env_steps),
                        p.stages,
                        run.dir.display()
                    )),
                }
            }
        }
        if !listed {
            md.push_str(&format!("| {name} | — | — | not run | | |\n"));
        }
        if made > 1 {
            let cells: Vec<String> = pooled.iter().map(|&c| cell(c)).collect();
            md.push_str(&format!(
                "| **{name}, {made} seeds pooled** | all | {} (mean) | **{}** |\n",
                millions(pooled_steps / made as u64),
                cells.join("** | **")
            ));
        }
    }
    Ok(md)
}

/// Parses `ARM@SEED=RUN_DIR` (`ARM`: `none`, `ocl` or `geo`).
pub fn parse_ablation_run(arg: &str) -> std::result::Result<AblationRun, String> {
    let expected = "expected ARM@SEED=RUN_DIR with ARM one of none, ocl, geo";
    let (head, dir) = arg
        .split_once('=')
        .ok_or_else(|| format!("{arg}: {expected}"))?;
    let (arm, seed) = head
        .split_once('@')
        .ok_or_else(|| format!("{arg}: {expected}"))?;
    let arm = match arm {
        "none" => CurriculumChoice::None,
        "ocl" => CurriculumChoice::Ocl,
        "geo" => CurriculumChoice::Geo,
        other => return Err(format!("{arg}: arm {other:?}: {expected}")),
    };
    let seed = seed
        .parse()
        .map_err(|_| format!("{arg}: seed {seed:?} is not a whole number: {expected}"))?;
    Ok(AblationRun {
        arm,
        seed,
        dir: PathBuf::from(dir),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::manifest::{DistillResult, PpoResult, StageRecord};
    use crate::pipeline::{MANIFEST_FORMAT, MANIFEST_VERSION};

    fn ppo(name: &str, env_steps: u64) -> StageRecord {
        StageRecord {
            name: name.into(),
            seed: 0,
            wall_s: 0.0,
            result: StageResult::Ppo(PpoResult {
                tasks: 1,
                iterations: 1,
                env_steps,
                saturated: true,
                last_success: None,
                selected: None,
            }),
        }
    }

    fn eval(name: &str, train: (usize, usize), wedge: (usize, usize)) -> StageRecord {
        let split = |s: Split, (k, n): (usize, usize)| SplitResult {
            split: split_name(s).into(),
            episodes: n,
            successes: k,
            success_rate: k as f64 / n as f64,
            sticky_successes: k,
            sticky_success_rate: k as f64 / n as f64,
            mean_reward: 0.0,
            categories: Vec::new(),
        };
        StageRecord {
            name: name.into(),
            seed: 0,
            wall_s: 0.0,
            result: StageResult::Eval {
                splits: vec![
                    split(Split::Train, train),
                    split(Split::TestUnseenCategory, wedge),
                ],
            },
        }
    }

    fn write_run(root: &Path, stages: Vec<StageRecord>) {
        std::fs::create_dir_all(root).unwrap();
        Manifest {
            format: MANIFEST_FORMAT.into(),
            version: MANIFEST_VERSION,
            config_sha256: String::new(),
            stages,
            finished: false,
            forked_from: None,
        }
        .save(root)
        .unwrap();
    }

    #[test]
    fn rows_take_each_arms_evaluations_with_the_steps_before_them_and_pool_the_seeds() {
        let tmp = tempfile::tempdir().unwrap();
        let geo5 = tmp.path().join("geo5");
        let geo6 = tmp.path().join("geo6");
        let none5 = tmp.path().join("none5");
        let distill = StageRecord {
            name: "013-gigsl1-distill".into(),
            seed: 0,
            wall_s: 0.0,
            result: StageResult::Distill(DistillResult {
                teachers: 2,
                iterations: 4,
                env_steps: 500,
                action_loss: 0.0,
                value_loss: 0.0,
            }),
        };
        write_run(
            &geo5,
            vec![
                ppo("004-level-0", 1_000_000),
                ppo("005-level-1", 2_000_000),
                eval("006-eval-sg1", (70, 100), (5, 10)),
                ppo("007-gigsl1-specialist-00", 1_000),
                distill.clone(),
                eval("009-eval-sg2", (80, 100), (4, 10)),
            ],
        );
        write_run(
            &geo6,
            vec![
                ppo("004-level-0", 3_000_000),
                eval("005-eval-sg1", (90, 100), (7, 10)),
                distill,
                eval("007-eval-sg2", (60, 100), (3, 10)),
            ],
        );
        write_run(&none5, vec![ppo("004-level-0", 4_000_000)]);
        let run = |arm, seed, dir: &Path| AblationRun {
            arm,
            seed,
            dir: dir.to_path_buf(),
        };
        let md = ablation_table_markdown(&[
            run(CurriculumChoice::Geo, 6, &geo6),
            run(CurriculumChoice::Geo, 5, &geo5),
            run(CurriculumChoice::None, 5, &none5),
        ])
        .unwrap();
        let lines: Vec<&str> = md.lines().filter(|l| l.starts_with("| ")).collect();
        // Header; none (unfinished); OCL (not run); geo 5, 6, pooled; + GiGSL 5, 6, pooled.
        assert_eq!(lines.len(), 9, "{md}");
        assert!(
            lines[1].starts_with("| No Curriculum | 5 | 4.00 M so far | not finished (1 stages")
        );
        assert_eq!(lines[2], "| OCL | — | — | not run | | |");
        assert_eq!(
            lines[3],
            "| GeoCurriculum | 5 | 3.00 M | 70.0% (70/100) | — | 50.0% (5/10) |"
        );
        assert_eq!(
            lines[4],
            "| GeoCurriculum | 6 | 3.00 M | 90.0% (90/100) | — | 70.0% (7/10) |"
        );
        assert_eq!(
            lines[5],
            "| **GeoCurriculum, 2 seeds pooled** | all | 3.00 M (mean) | **80.0% (160/200)** | **—** | **60.0% (12/20)** |"
        );
        // The specialist's and the distillation's steps count toward SG_2.
        assert!(lines[6].starts_with("| GeoCurriculum + GiGSL | 5 | 3.00 M | 80.0% (80/100)"));
        assert!(md.contains("| **GeoCurriculum + GiGSL, 2 seeds pooled** | all | 3.00 M (mean) | **70.0% (140/200)**"));
        assert_eq!(run_progress(&geo5).unwrap().evals[1].env_steps, 3_001_500);
    }

    #[test]
    fn a_bad_run_argument_names_what_was_expected() {
        assert!(parse_ablation_run("geo@6=runs/x").is_ok());
        for bad in ["geo=runs/x", "curl@6=runs/x", "geo@six=runs/x", "geo@6"] {
            let e = parse_ablation_run(bad).unwrap_err();
            assert!(e.starts_with(bad) && e.contains("ARM@SEED=RUN_DIR"), "{e}");
        }
    }

    #[test]
    fn a_folder_without_a_manifest_is_refused_by_name() {
        let tmp = tempfile::tempdir().unwrap();
        let e = run_progress(tmp.path()).unwrap_err().to_string();
        assert!(
            e.contains("pipeline.json") && e.contains("no pipeline manifest"),
            "{e}"
        );
    }
}
