//! `unidex report --run R`: a run folder as a page a person reads, `R/report/report.md` with PNGs
//! beside it: the learning curve (for a pipeline, the Fig. 4 layout of UniDexGrasp++: every stage's
//! rollout success and every generalist's evaluation against the run's env steps), success per
//! split and per object category (bar charts), the GeoClusters with the categories that fall in
//! each, and env steps and wall time per stage.
//!
//! Everything is read back from the run folder (`config.toml`, `metrics.jsonl`, `eval.json`,
//! `pipeline.json`, the stage folders, and `demo/demo.json` when `unidex demo --out RUN/demo` ran
//! the run's exported blob through the runtime); nothing is re-simulated, so a report of a finished run is
//! written in seconds and the same folder always gives the same `report.md`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use unidex_sim::objects::Split;

use crate::pipeline::{
    load_assignment, plot_pipeline_curves, stages_dir, Manifest, StageRecord, StageResult,
};
use crate::plot::{learning_curve, plot_bars, BarGroup};
use crate::train::run_dir::write_atomic;
use crate::train::{RunDir, SplitResult, TrainConfig};
use crate::{Result, TrainError};

/// What `unidex demo` measured of an exported blob through the runtime (`OUT/demo.json`); a run's
/// report shows it when the demo's `--out` was `RUN/demo`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemoSummary {
    /// The blob, as given on the command line.
    pub policy: String,
    /// One entry per evaluation split.
    pub splits: Vec<DemoSplit>,
}

/// One split of a [`DemoSummary`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemoSplit {
    /// `train`, `unseen objects` or `unseen categories`.
    pub split: String,
    /// Episodes run (spread evenly over the split's evaluation tasks).
    pub episodes: usize,
    /// Episodes successful at their last step.
    pub successes: usize,
    /// The first episode's MCAP file, beside `demo.json`.
    pub record: String,
}

/// The file name of a [`DemoSummary`] inside the demo's output folder.
pub const DEMO_SUMMARY: &str = "demo.json";

/// Where a run's report looks for the demo of its exported blob.
pub fn demo_dir(run: &Path) -> PathBuf {
    run.join("demo")
}

/// The report's folder inside run folder `run`.
pub fn report_dir(run: &Path) -> PathBuf {
    run.join("report")
}

/// What [`write_report`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// `report.md`.
    pub markdown: PathBuf,
    /// The PNGs beside it.
    pub images: Vec<PathBuf>,
}

fn bad(path: &Path, message: impl Into<String>) -> TrainError {
    TrainError::RunDir {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Reads `eval.json` of `dir` when it exists.
fn read_eval(dir: &Path) -> Result<Option<Vec<SplitResult>>> {
    read_json(&dir.join("eval.json"), "evaluation file")
}

/// Reads the JSON file `path` when it exists; a damaged one is an error naming it and `what` it
/// should be.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<Option<T>> {
    if !path.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| bad(path, format!("not a valid {what}: {e}")))
}

/// The "through the runtime" section, when `RUN/demo/demo.json` exists.
fn demo_section(md: &mut String, run: &Path) -> Result<()> {
    let path = demo_dir(run).join(DEMO_SUMMARY);
    let Some(demo) = read_json::<DemoSummary>(&path, "`unidex demo` summary")? else {
        return Ok(());
    };
    let _ = writeln!(
        md,
        "## The exported policy through the runtime\n\n`{}` (int8) in the runtime's `Controller` \
         at 1 kHz with the safety layer, on the evaluation tasks of each split (`unidex demo`; \
         success at the last step):\n\n| split | episodes | success | first episode |\n\
         |---|---:|---:|---|",
        demo.policy
    );
    for s in &demo.splits {
        let _ = writeln!(
            md,
            "| {} | {} | {} ({}) | [`{}`](../demo/{}) |",
            s.split,
            s.episodes,
            s.successes,
            pct(s.successes as f64 / s.episodes.max(1) as f64),
            s.record,
            s.record
        );
    }
    md.push('\n');
    Ok(())
}

fn hours(s: f64) -> String {
    if s >= 3600.0 {
        format!("{:.2} h", s / 3600.0)
    } else if s >= 60.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{s:.1} s")
    }
}

fn steps(n: u64) -> String {
    if n >= 1_000_000 {
        format!("{:.2} M", n as f64 / 1e6)
    } else if n >= 1_000 {
        format!("{:.1} k", n as f64 / 1e3)
    } else {
        n.to_string()
    }
}

fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

/// The env steps a stage collected (0 for stages that run no env).
fn stage_steps(r: &StageRecord) -> u64 {
    match &r.result {
        StageResult::Ppo(p) => p.env_steps,
        StageResult::Distill(d) => d.env_steps,
        StageResult::Vision(v) => v.env_steps,
        _ => 0,
    }
}

fn stage_kind(r: &StageRecord) -> &'static str {
    match &r.result {
        StageResult::Geometry { .. } => "geometry encoder",
        StageResult::Clustering { .. } => "clustering",
        StageResult::Curriculum { .. } => "curriculum",
        StageResult::Ppo(_) => "PPO",
        StageResult::Distill(_) => "distillation",
        StageResult::Eval { .. } => "evaluation",
        StageResult::Vision(v) => match v.step {
            crate::pipeline::VisionStep::Distill => "vision distillation",
            crate::pipeline::VisionStep::Specialist => "vision specialist (PPO, backbone frozen)",
            crate::pipeline::VisionStep::Eval => "vision evaluation",
        },
    }
}

/// The success table and the two bar charts (per split, per category) of `eval`.
fn success_section(
    md: &mut String,
    dir: &Path,
    eval: &[SplitResult],
    images: &mut Vec<PathBuf>,
) -> Result<()> {
    md.push_str("## Success per split\n\n");
    md.push_str(&crate::train::eval_markdown(eval));
    let splits = dir.join("splits.png");
    let groups: Vec<BarGroup> = eval
        .iter()
        .map(|r| BarGroup {
            label: format!("{} ({})", r.split, r.episodes),
            values: vec![100.0 * r.success_rate, 100.0 * r.sticky_success_rate],
        })
        .collect();
    plot_bars(
        &splits,
        "Success per split (mean action)",
        "success (%)",
        &["last step", "sticky (any step)"],
        &groups,
    )?;
    md.push_str("\n![success per split](splits.png)\n\n");
    images.push(splits);
    if eval.iter().all(|r| r.categories.is_empty()) {
        md.push_str(
            "No per-category counts in this `eval.json` (written before they were recorded).\n\n",
        );
        return Ok(());
    }
    md.push_str("## Success per category\n\n");
    // One group per category (in order of first appearance), one bar per split it is in.
    let names: Vec<&str> = eval.iter().map(|r| r.split.as_str()).collect();
    let mut groups: Vec<BarGroup> = Vec::new();
    for (j, r) in eval.iter().enumerate() {
        for c in &r.categories {
            let at = match groups.iter().position(|g| g.label == c.category) {
                Some(i) => i,
                None => {
                    groups.push(BarGroup {
                        label: c.category.clone(),
                        values: vec![f64::NAN; eval.len()],
                    });
                    groups.len() - 1
                }
            };
            groups[at].values[j] = 100.0 * c.success_rate();
        }
    }
    let cats = dir.join("categories.png");
    plot_bars(
        &cats,
        "Success per object category (last step, mean action)",
        "success (%)",
        &names,
        &groups,
    )?;
    md.push_str(
        "![success per category](categories.png)\n\n(the table is in the section above)\n\n",
    );
    images.push(cats);
    Ok(())
}

/// The clusters of the pipeline's clustering stage with the categories of their training tasks.
fn cluster_section(
    md: &mut String,
    root: &Path,
    cfg: &TrainConfig,
    manifest: &Manifest,
) -> Result<()> {
    let Some(stage) = manifest
        .stages
        .iter()
        .find(|s| matches!(s.result, StageResult::Clustering { .. }))
    else {
        return Ok(());
    };
    let StageResult::Clustering { method, sizes } = &stage.result else {
        unreachable!("matched above");
    };
    let source = RunDir::new(root).config_path().display().to_string();
    let cats = cfg.tasks.task_categories(Split::Train, &source)?;
    let assignment = load_assignment(&stages_dir(root).join(&stage.name), cats.len(), sizes.len())?;
    let _ = writeln!(
        md,
        "## Clusters\n\n{method:?} clustering into {} clusters of the {} training tasks \
         (stage `{}`); the categories of each cluster's tasks:\n\n\
         | cluster | tasks | categories (tasks) |\n|---:|---:|---|",
        sizes.len(),
        cats.len(),
        stage.name
    );
    for (c, size) in sizes.iter().enumerate() {
        let mut by: BTreeMap<&str, usize> = BTreeMap::new();
        for (t, &a) in assignment.iter().enumerate() {
            if a == c {
                *by.entry(cats[t].as_str()).or_default() += 1;
            }
        }
        let list: Vec<String> = by.iter().map(|(k, v)| format!("{k} ({v})")).collect();
        let _ = writeln!(md, "| {c} | {size} | {} |", list.join(", "));
    }
    md.push('\n');
    Ok(())
}

/// Writes `report/report.md` and its PNGs for run folder `run` (a single `unidex train` run or a
/// pipeline run); errors name the file that is missing or damaged.
pub fn write_report(run: &Path) -> Result<Report> {
    let rd = RunDir::new(run);
    let cfg_path = rd.config_path();
    if !cfg_path.exists() {
        return Err(bad(
            &cfg_path,
            "not a run folder of `unidex train` (no config.toml)",
        ));
    }
    let cfg = rd.load_config()?;
    let dir = report_dir(run);
    std::fs::create_dir_all(&dir).map_err(|source| TrainError::Io {
        path: dir.clone(),
        source,
    })?;
    let mut images = Vec::new();
    let mut md = String::new();
    let name = run
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| run.display().to_string());
    let _ = writeln!(
        md,
        "# Report of run `{name}`\n\nWritten by `unidex report --run {}` from the run folder alone \
         (its config, metrics, evaluation and stage records).\n",
        run.display()
    );
    let manifest = Manifest::load(run)?;
    let curve = dir.join("curve.png");
    let (total_steps, total_wall, eval) = match &manifest {
        Some(m) => {
            plot_pipeline_curves(&curve, &[(name.clone(), run.to_path_buf())])?;
            let steps: u64 = m.stages.iter().map(stage_steps).sum();
            let wall: f64 = m.stages.iter().map(|s| s.wall_s).sum();
            // The published generalist's evaluation, or the newest evaluation stage's.
            let eval = match read_eval(run)? {
                Some(e) => Some(e),
                None => m.stages.iter().rev().find_map(|s| match &s.result {
                    StageResult::Eval { splits } => Some(splits.clone()),
                    _ => None,
                }),
            };
            (steps, wall, eval)
        }
        None => {
            let metrics = rd.read_metrics()?;
            if metrics.is_empty() {
                return Err(bad(&rd.metrics_path(), "no iteration logged yet"));
            }
            learning_curve(&curve, &name, &metrics, 4)?;
            let last = metrics.last().expect("not empty");
            let steps = last["env_steps"].as_u64().unwrap_or(0);
            let wall = last["wall_s"].as_f64().unwrap_or(0.0);
            (steps, wall, read_eval(run)?)
        }
    };
    images.push(curve);
    let kind = match &manifest {
        Some(m) => format!(
            "pipeline, {} stages done{}",
            m.stages.len(),
            if m.finished {
                ", finished"
            } else {
                ", not finished"
            }
        ),
        None => "one PPO run".into(),
    };
    let _ = writeln!(
        md,
        "| | |\n|---|---|\n| kind | {kind} |\n| seed | {} |\n| training categories | {} |\n\
         | envs per update | {} |\n| env steps | {} |\n| {} | {} |\n",
        cfg.seed,
        if cfg.tasks.categories.is_empty() {
            "all seen categories".to_string()
        } else {
            cfg.tasks.categories.join(", ")
        },
        cfg.ppo.num_envs,
        steps(total_steps),
        if manifest.is_some() {
            // Stages that ran side by side (the GiGSL specialists) overlap in this sum.
            "wall time, summed over the stages"
        } else {
            "training wall time"
        },
        hours(total_wall)
    );
    md.push_str("## Learning curve\n\n![learning curve](curve.png)\n\n");
    match &eval {
        Some(e) => success_section(&mut md, &dir, e, &mut images)?,
        None => md.push_str("## Success per split\n\nNot evaluated yet (no `eval.json`).\n\n"),
    }
    demo_section(&mut md, run)?;
    if let Some(m) = &manifest {
        cluster_section(&mut md, run, &cfg, m)?;
        md.push_str(
            "## Stages\n\n| stage | kind | env steps | wall time | result |\n|---|---|---:|---:|---|\n",
        );
        for s in &m.stages {
            let _ = writeln!(
                md,
                "| `{}` | {} | {} | {} | {} |",
                s.name,
                stage_kind(s),
                steps(stage_steps(s)),
                hours(s.wall_s),
                s.result.summary()
            );
        }
        md.push('\n');
        let eval_rows: Vec<(&str, &[SplitResult])> = m
            .stages
            .iter()
            .filter_map(|s| match &s.result {
                StageResult::Eval { splits } => Some((s.name.as_str(), splits.as_slice())),
                // The vision generalists (`eval-vgN`) after the state ones.
                StageResult::Vision(v) if v.step == crate::pipeline::VisionStep::Eval => {
                    Some((s.name.as_str(), v.splits.as_slice()))
                }
                _ => None,
            })
            .collect();
        if !eval_rows.is_empty() {
            md.push_str("## Generalists\n\n| stage | ");
            let names: Vec<&str> = eval_rows[0].1.iter().map(|r| r.split.as_str()).collect();
            md.push_str(&names.join(" | "));
            md.push_str(" |\n|---|");
            md.push_str(&"---:|".repeat(names.len()));
            md.push('\n');
            for (stage, splits) in eval_rows {
                let cells: Vec<String> = splits.iter().map(|r| pct(r.success_rate)).collect();
                let _ = writeln!(md, "| `{stage}` | {} |", cells.join(" | "));
            }
            md.push('\n');
        }
    }
    let markdown = dir.join("report.md");
    write_atomic(&markdown, md.as_bytes())?;
    Ok(Report { markdown, images })
}
