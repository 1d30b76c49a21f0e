//! The entry points: `unidex train` on a `[pipeline]` config ([`run_pipeline`]), and `unidex stage`,
//! which runs one stage as a separate process ([`run_stage`]) or lists the stages that can run now
//! ([`ready_stages`]).

use std::path::Path;

use unidex_sim::objects::Split;

use super::control::{Control, StopAt};
use super::driver::{Driver, Exit, Mode};
use super::gigsl::walk;
use super::manifest::{config_sha256, first_difference, Manifest, StageRecord};
use super::publish::{publish, GeneralistEval};
use super::stage_env::{stages_dir, Shared};
use crate::train::{load_hand, Progress, RunDir, TrainConfig};
use crate::{Result, TrainError};

/// How [`run_pipeline`] runs.
#[derive(Clone, Debug, Default)]
pub struct PipelineOptions {
    /// Continue the run in the folder: skip the stages its manifest lists as done and resume the
    /// others from their newest checkpoints. Without it the folder must not hold a run yet.
    pub resume: bool,
    /// Stop early, as if killed there (tests).
    pub stop_at: Option<StopAt>,
    /// Where the stages run: the local pool (default) or Slurm job arrays.
    pub executor: super::Executor,
}

/// What a call of [`run_pipeline`] did.
#[derive(Clone, Debug)]
pub struct PipelineSummary {
    /// True when every stage is done and the final generalist is the run's policy.
    pub finished: bool,
    /// Stages met, in order (`NNN-label`).
    pub stages: Vec<String>,
    /// Stages this call ran to their end.
    pub ran: Vec<String>,
    /// Every generalist's evaluation (when finished).
    pub generalists: Vec<GeneralistEval>,
    /// Every vision generalist's evaluation (when finished, with `[pipeline.vision]`).
    pub vision: Vec<GeneralistEval>,
    /// `RUN_DIR/eval.md` (when finished).
    pub eval_markdown: Option<String>,
}

pub(super) fn run_dir_error(path: &Path, message: String) -> TrainError {
    TrainError::RunDir {
        path: path.to_path_buf(),
        message,
    }
}

/// The manifest of the run of `cfg` at `root`, created (with `config.toml`) for a new run. With
/// `resume`, an existing run must have been started with the same config (up to `threads` and
/// `pipeline.workers`); without it, the folder must not hold a run.
fn open(cfg: &TrainConfig, root: &Path, resume: bool) -> Result<Manifest> {
    if cfg.pipeline.is_none() {
        return Err(run_dir_error(
            root,
            "the config has no [pipeline] section".into(),
        ));
    }
    let run = RunDir::new(root);
    let manifest = Manifest::load(root)?;
    let holds_run =
        manifest.is_some() || stages_dir(root).exists() || !run.checkpoint_iterations()?.is_empty();
    if !resume && holds_run {
        return Err(run_dir_error(
            root,
            "already holds a run: pass --resume to continue it, or choose another --out".into(),
        ));
    }
    let old = if run.config_path().exists() {
        Some(run.load_config()?)
    } else {
        None
    };
    let differs = old.as_ref().and_then(|old| first_difference(old, cfg));
    if let Some(m) = manifest {
        if m.config_sha256 != config_sha256(cfg) {
            return Err(run_dir_error(
                &Manifest::path(root),
                format!(
                    "the run was started with a different config (first difference: `{}`, see \
                     config.toml); resume it with the same one",
                    differs.unwrap_or_else(|| "config.toml itself was changed".into())
                ),
            ));
        }
        return Ok(m);
    }
    if let Some(field) = differs {
        return Err(run_dir_error(
            &run.config_path(),
            format!("the run was started with a different config (first difference: `{field}`)"),
        ));
    }
    run.init(cfg)?;
    let m = Manifest::new(cfg);
    m.save(root)?;
    Ok(m)
}

fn shared(cfg: &TrainConfig, root: &Path) -> Result<Shared> {
    let source = RunDir::new(root).config_path().display().to_string();
    Ok(Shared {
        cfg: cfg.clone(),
        root: root.to_path_buf(),
        model: load_hand(cfg)?,
        train: cfg.tasks.build(Split::Train, &source)?,
        source,
    })
}

/// The config and manifest of an existing pipeline run, read only (other processes may be
/// running its stages).
pub(super) fn existing(root: &Path) -> Result<(TrainConfig, Manifest)> {
    let run = RunDir::new(root);
    let cfg = run.load_config()?;
    if cfg.pipeline.is_none() {
        return Err(run_dir_error(
            &run.config_path(),
            "has no [pipeline] section: not a pipeline run".into(),
        ));
    }
    let m = match Manifest::load(root)? {
        Some(m) if m.config_sha256 != config_sha256(&cfg) => {
            return Err(run_dir_error(
                &Manifest::path(root),
                "was written for a different config than config.toml".into(),
            ))
        }
        Some(m) => m,
        None => Manifest::new(&cfg),
    };
    Ok((cfg, m))
}

/// Runs the state-based pipeline of `cfg` in `root` (see [`super`]): every stage not done yet, the
/// specialists of a GiGSL iteration on a local pool; then publishes the final generalist. A call
/// stopped by `opts.stop_at` returns with `finished: false`; `opts.resume` continues it, ending
/// bit-identical to an uninterrupted run.
pub fn run_pipeline(
    cfg: &TrainConfig,
    root: &Path,
    opts: &PipelineOptions,
    progress: &mut dyn Progress,
) -> Result<PipelineSummary> {
    let manifest = open(cfg, root, opts.resume)?;
    let shared = shared(cfg, root)?;
    let done = manifest.stages.len();
    let mut d = Driver::new(
        cfg,
        root,
        manifest,
        Mode::Run,
        Control::new(opts.stop_at.clone()),
        progress,
    )
    .with_executor(opts.executor.clone());
    d.message(&format!(
        "pipeline in {}: {} training tasks, {done} stages done before",
        root.display(),
        shared.train.tasks.len()
    ));
    let walked = match walk(&mut d, &shared) {
        Ok(w) => Some(w),
        Err(Exit::Stopped) => None,
        Err(Exit::Error(e)) => return Err(e),
        Err(_) => unreachable!("only Mode::One and Mode::List end a walk otherwise"),
    };
    let eval_markdown = match &walked {
        Some(w) => Some(publish(&d, w)?),
        None => {
            d.message("pipeline stopped; `unidex train --resume` continues it");
            None
        }
    };
    let ran = d.ran.lock().unwrap_or_else(|e| e.into_inner()).clone();
    Ok(PipelineSummary {
        finished: walked.is_some(),
        stages: d.names.clone(),
        ran,
        vision: walked
            .as_ref()
            .map(|w| w.vision.clone())
            .unwrap_or_default(),
        generalists: walked.map(|w| w.generalists).unwrap_or_default(),
        eval_markdown,
    })
}

/// Creates the pipeline run of `cfg` at `root` without running a stage (for [`run_stage`] on a new
/// folder), or checks that an existing one was started with the same config.
pub fn init_pipeline(cfg: &TrainConfig, root: &Path) -> Result<()> {
    open(cfg, root, true).map(|_| ())
}

/// Runs the one stage `stage` (its folder name `NNN-label` or its label) of the pipeline run at
/// `root`, whose earlier stages must be done, and writes its `result.json` (the manifest is left to
/// `unidex train --resume`, which adopts the stage). A partly run stage resumes from its
/// checkpoints; a done one returns its record. This is how specialists run as separate jobs.
pub fn run_stage(root: &Path, stage: &str, progress: &mut dyn Progress) -> Result<StageRecord> {
    let (cfg, manifest) = existing(root)?;
    let shared = shared(&cfg, root)?;
    let mut d = Driver::new(
        &cfg,
        root,
        manifest,
        Mode::One(stage.into()),
        Control::new(None),
        progress,
    );
    match walk(&mut d, &shared) {
        Err(Exit::One(rec)) => Ok(rec),
        Err(Exit::NotReady(first)) => Err(run_dir_error(
            root,
            format!(
                "stage `{stage}` cannot run yet: {} must finish first",
                first.join(", ")
            ),
        )),
        Err(Exit::Error(e)) => Err(e),
        Ok(_) => Err(run_dir_error(
            root,
            format!(
                "this run has no stage `{stage}`; its stages are {}",
                d.names.join(", ")
            ),
        )),
        Err(Exit::Stopped | Exit::Ready(_)) => unreachable!("no stop point in Mode::One"),
    }
}

/// The stages of the run at `root` that can run now (all their inputs done), e.g. the specialists
/// of the current GiGSL iteration; empty when every stage is done.
pub fn ready_stages(root: &Path) -> Result<Vec<String>> {
    let (cfg, manifest) = existing(root)?;
    let shared = shared(&cfg, root)?;
    let mut quiet = crate::train::Quiet;
    let mut d = Driver::new(
        &cfg,
        root,
        manifest,
        Mode::List,
        Control::new(None),
        &mut quiet,
    );
    match walk(&mut d, &shared) {
        Err(Exit::Ready(names)) => Ok(names),
        Ok(_) => Ok(Vec::new()),
        Err(Exit::Error(e)) => Err(e),
        Err(_) => unreachable!("Mode::List runs nothing"),
    }
}
