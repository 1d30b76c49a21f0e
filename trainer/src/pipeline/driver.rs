//! Runs stages: numbers them, skips those done (in the manifest, or with a `result.json` written by
//! another process), runs the rest — a batch of independent stages (the specialists of one GiGSL
//! iteration) on a local pool of worker threads — and records each as done.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Mutex};
use std::time::Instant;

use faer::Par;

use super::control::{Control, StageProgress};
use super::manifest::{read_stage_result, write_stage_result, Manifest, StageRecord};
use super::slurm::{self, Executor, SlurmOptions};
use super::stage_env::{stages_dir, Ran, Shared, StageEnv};
use super::{stage_seed, StageResult};
use crate::train::{with_threads, Progress, RunDir, TrainConfig};
use crate::{Result, TrainError};

/// The work of one stage, given its environment and thread policy.
pub(crate) type Job<'j> = Box<dyn FnOnce(&mut StageEnv, Par) -> Result<Ran> + Send + 'j>;

/// Boxes a stage's work (a closure's signature is inferred from this bound).
pub(crate) fn job<'j>(f: impl FnOnce(&mut StageEnv, Par) -> Result<Ran> + Send + 'j) -> Job<'j> {
    Box::new(f)
}

/// What the driver is asked to do.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Mode {
    /// Run every stage not done, recording each in the manifest (`unidex train`).
    Run,
    /// Run only the named stage (its full name or label), if its inputs are done
    /// (`unidex stage --stage`); the manifest is not written (another process may be writing it).
    One(String),
    /// Run nothing: report the stages that could run now (`unidex stage`).
    List,
}

/// Why the walk through the pipeline ended before its end.
pub(crate) enum Exit {
    /// An error.
    Error(TrainError),
    /// The stop signal.
    Stopped,
    /// [`Mode::One`]: the stage ran (or was already done).
    One(StageRecord),
    /// [`Mode::One`]: the named stage is not reached yet; these stages must run first.
    NotReady(Vec<String>),
    /// [`Mode::List`]: these stages can run now.
    Ready(Vec<String>),
}

impl From<TrainError> for Exit {
    fn from(e: TrainError) -> Self {
        Exit::Error(e)
    }
}

/// The result of a walk step.
pub(crate) type Flow<T> = std::result::Result<T, Exit>;

/// Stage bookkeeping of one call.
pub(crate) struct Driver<'p> {
    /// The run's config.
    pub cfg: TrainConfig,
    /// The run folder.
    pub root: PathBuf,
    mode: Mode,
    manifest: Mutex<Manifest>,
    control: Control,
    progress: Mutex<&'p mut dyn Progress>,
    /// Stages met so far, in order.
    pub names: Vec<String>,
    /// Stages finished by this call.
    pub ran: Mutex<Vec<String>>,
    /// Worker threads in all (`cfg.threads`, or every core).
    threads: usize,
    /// Where [`Mode::Run`] runs the stages.
    executor: Executor,
}

impl<'p> Driver<'p> {
    /// A driver of the run of `cfg` at `root`, starting from `manifest`.
    pub(crate) fn new(
        cfg: &TrainConfig,
        root: &Path,
        manifest: Manifest,
        mode: Mode,
        control: Control,
        progress: &'p mut dyn Progress,
    ) -> Self {
        let threads = match cfg.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            t => t,
        };
        Driver {
            cfg: cfg.clone(),
            root: root.to_path_buf(),
            mode,
            manifest: Mutex::new(manifest),
            control,
            progress: Mutex::new(progress),
            names: Vec::new(),
            ran: Mutex::new(Vec::new()),
            threads,
            executor: Executor::Local,
        }
    }

    /// The same driver running its stages with `executor` (in [`Mode::Run`]).
    pub(crate) fn with_executor(mut self, executor: Executor) -> Self {
        self.executor = executor;
        self
    }

    /// A free-form progress message.
    pub(crate) fn message(&self, text: &str) {
        let mut p = self.progress.lock().unwrap_or_else(|e| e.into_inner());
        p.message(text);
    }

    /// The manifest as it stands.
    pub(crate) fn manifest(&self) -> Manifest {
        self.manifest
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Marks the run finished in the manifest.
    pub(crate) fn finish(&self) -> Result<()> {
        let mut m = self.manifest.lock().unwrap_or_else(|e| e.into_inner());
        m.finished = true;
        m.save(&self.root)
    }

    /// The folder of stage `name`.
    pub(crate) fn dir(&self, name: &str) -> PathBuf {
        stages_dir(&self.root).join(name)
    }

    /// The policy folder a PPO or distillation stage hands on: its final checkpoint, or a PPO
    /// stage's selected snapshot (`train.select_every`).
    pub(crate) fn checkpoint(&self, rec: &StageRecord) -> Result<PathBuf> {
        let iterations = match &rec.result {
            StageResult::Ppo(r) => {
                let run = RunDir::new(&self.dir(&rec.name));
                return Ok(match r.selected {
                    Some(s) => run.best_path(s.iteration),
                    None => run.checkpoint_path(r.iterations),
                });
            }
            StageResult::Distill(r) => r.iterations,
            other => {
                return Err(TrainError::RunDir {
                    path: self.dir(&rec.name),
                    message: format!("a {other:?} stage has no policy checkpoint"),
                })
            }
        };
        Ok(RunDir::new(&self.dir(&rec.name)).checkpoint_path(iterations))
    }

    /// The record of stage `name` if it is done: from the manifest, or adopted from its folder's
    /// `result.json` (finished by another process, or killed before the manifest was written).
    fn done(&self, name: &str) -> Result<Option<StageRecord>> {
        if let Some(r) = self.manifest().get(name) {
            return Ok(Some(r.clone()));
        }
        match read_stage_result(&self.dir(name), &self.cfg)? {
            Some(rec) => {
                self.record(&rec, false)?;
                Ok(Some(rec))
            }
            None => Ok(None),
        }
    }

    /// Adds a finished stage to the manifest (written in [`Mode::Run`]).
    fn record(&self, rec: &StageRecord, ran: bool) -> Result<()> {
        let mut m = self.manifest.lock().unwrap_or_else(|e| e.into_inner());
        if m.get(&rec.name).is_none() {
            // In stage order (the numbers), whatever order parallel stages finished in.
            m.stages.push(rec.clone());
            m.stages.sort_by(|a, b| a.name.cmp(&b.name));
            if self.mode == Mode::Run {
                m.save(&self.root)?;
            }
        }
        if ran {
            self.ran
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(rec.name.clone());
        }
        Ok(())
    }

    /// One stage: done already, or run now.
    pub(crate) fn stage(&mut self, shared: &Shared, label: &str, job: Job) -> Flow<StageRecord> {
        let mut v = self.batch(shared, vec![(label.to_string(), job)])?;
        Ok(v.pop().expect("one record"))
    }

    /// Independent stages (they read only stages before them): the ones not done run on a pool of
    /// `pipeline.workers` threads, each stage in its own rayon pool with its share of the threads.
    /// Each stage's random streams come from its own seed, so the results do not depend on the pool.
    pub(crate) fn batch(
        &mut self,
        shared: &Shared,
        jobs: Vec<(String, Job)>,
    ) -> Flow<Vec<StageRecord>> {
        let mut pending = VecDeque::new();
        let mut records = Vec::with_capacity(jobs.len());
        for (i, (label, job)) in jobs.into_iter().enumerate() {
            let name = format!("{:03}-{label}", self.names.len() + 1);
            self.names.push(name.clone());
            let rec = self.done(&name)?;
            if rec.is_none() {
                pending.push_back((i, name, label, job));
            }
            records.push(rec);
        }
        if let Mode::One(target) = &self.mode {
            let hit = records.iter().flatten().find(|r| {
                &r.name == target || r.name.split_once('-').is_some_and(|(_, l)| l == target)
            });
            if let Some(rec) = hit {
                return Err(Exit::One(rec.clone()));
            }
        }
        if pending.is_empty() {
            return Ok(records.into_iter().map(|r| r.expect("done")).collect());
        }
        match &self.mode {
            Mode::Run => {}
            Mode::List => return Err(Exit::Ready(pending.into_iter().map(|j| j.1).collect())),
            Mode::One(target) => {
                let hit = pending
                    .iter()
                    .position(|j| &j.1 == target || &j.2 == target);
                let Some(k) = hit else {
                    return Err(Exit::NotReady(pending.into_iter().map(|j| j.1).collect()));
                };
                let (_, name, label, job) = pending.remove(k).expect("listed");
                return match self.execute(shared, &name, &label, job, self.cfg.threads, true)? {
                    Some(rec) => Err(Exit::One(rec)),
                    None => Err(Exit::Stopped),
                };
            }
        }
        if let Executor::Slurm(opts) = &self.executor {
            let opts = opts.clone();
            return self.slurm_batch(&opts, pending, records);
        }
        let n = pending.len();
        let workers = match self.cfg.pipeline.as_ref().map_or(1, |p| p.workers) {
            0 => self.threads,
            w => w,
        }
        .clamp(1, n);
        let inner = if workers == 1 {
            self.cfg.threads
        } else {
            (self.threads / workers).max(1)
        };
        if workers > 1 {
            self.message(&format!(
                "{n} stages on {workers} workers of {inner} threads each"
            ));
        }
        let this = &*self;
        let queue = Mutex::new(pending);
        let (tx, rx) = mpsc::channel();
        let mut results: Vec<(usize, Result<Option<StageRecord>>)> = Vec::with_capacity(n);
        std::thread::scope(|s| {
            for _ in 0..workers {
                let (tx, queue) = (tx.clone(), &queue);
                s.spawn(move || loop {
                    if this.control.stopped() {
                        break;
                    }
                    let next = queue.lock().unwrap_or_else(|e| e.into_inner()).pop_front();
                    let Some((i, name, label, job)) = next else {
                        break;
                    };
                    let r = this.execute(shared, &name, &label, job, inner, workers == 1);
                    let failed = r.is_err();
                    let _ = tx.send((i, r));
                    if failed {
                        break;
                    }
                });
            }
            drop(tx);
            // Record each stage as it finishes (a kill later keeps it done).
            for (i, r) in rx {
                let r = match r {
                    Ok(Some(rec)) => this.record(&rec, true).map(|_| Some(rec)),
                    other => other,
                };
                results.push((i, r));
            }
        });
        results.sort_by_key(|r| r.0);
        let mut stopped = results.len() < n;
        for (i, r) in results {
            match r? {
                Some(rec) => records[i] = Some(rec),
                None => stopped = true,
            }
        }
        if stopped || records.iter().any(Option::is_none) {
            return Err(Exit::Stopped);
        }
        Ok(records.into_iter().map(|r| r.expect("done")).collect())
    }

    /// The stages of `pending` as one Slurm job array ([`super::slurm`]): submits those not locked
    /// by a live process (a job of an earlier driver, a `unidex stage` by hand), then polls until
    /// every stage's `result.json` is there, recording each as it appears. A task that leaves the
    /// queue, or a holder that lets go of its lock, without a result is an error naming the stage
    /// (and the job and its log). The jobs run `unidex stage`, which builds each stage's inputs
    /// from the run folder, so the closures of `pending` are not used.
    fn slurm_batch(
        &self,
        opts: &SlurmOptions,
        pending: VecDeque<(usize, String, String, Job)>,
        mut records: Vec<Option<StageRecord>>,
    ) -> Flow<Vec<StageRecord>> {
        enum Source {
            Task(usize),
            Held(super::stage_lock::LockHolder),
        }
        let mut waiting = Vec::new();
        let mut submit = Vec::new();
        for (i, name, _, _) in pending {
            match super::stage_lock::live_holder(&self.dir(&name))? {
                Some(h) => {
                    self.message(&format!(
                        "{name}: running already ({}), waiting for it",
                        h.describe()
                    ));
                    waiting.push((i, name, Source::Held(h)));
                }
                None => {
                    waiting.push((i, name.clone(), Source::Task(submit.len())));
                    submit.push(name);
                }
            }
        }
        let array = if submit.is_empty() {
            String::new()
        } else {
            let id = slurm::submit(opts, &self.root, &submit)?;
            self.message(&format!("Slurm job array {id}: {}", submit.join(", ")));
            id
        };
        while !waiting.is_empty() {
            if self.control.stopped() {
                return Err(Exit::Stopped);
            }
            // The queue first: a task missing from it has ended, so its result (written before
            // it exited) is visible below.
            let queued = if submit.is_empty() {
                Default::default()
            } else {
                slurm::queued_tasks(&array)?
            };
            let mut still = Vec::new();
            for (i, name, source) in waiting {
                let dir = self.dir(&name);
                if let Some(rec) = read_stage_result(&dir, &self.cfg)? {
                    self.record(&rec, true)?;
                    let by = match &source {
                        Source::Task(k) => format!("Slurm job {array}_{k}"),
                        Source::Held(h) => h.describe(),
                    };
                    self.message(&format!(
                        "{name}: done by {by} in {:.1} s: {}",
                        rec.wall_s,
                        rec.result.summary()
                    ));
                    records[i] = Some(rec);
                    continue;
                }
                let running = match &source {
                    Source::Task(k) => queued.contains(k),
                    Source::Held(_) => super::stage_lock::live_holder(&dir)?.is_some(),
                };
                if running {
                    still.push((i, name, source));
                    continue;
                }
                let (path, message) = match source {
                    Source::Task(k) => (
                        slurm::task_log(&self.root, &array, k),
                        format!(
                            "stage {name} ended in Slurm job {array}_{k} without a result ({}); \
                             its log is this file",
                            slurm::task_state(&array, k)
                        ),
                    ),
                    Source::Held(h) => (
                        dir.join(super::stage_lock::LOCK_FILE),
                        format!(
                            "stage {name} was let go by its holder ({}) without a result; \
                             `unidex train --resume` runs it again",
                            h.describe()
                        ),
                    ),
                };
                return Err(Exit::Error(TrainError::RunDir { path, message }));
            }
            waiting = still;
            if !waiting.is_empty() {
                slurm::pause(opts);
            }
        }
        Ok(records.into_iter().map(|r| r.expect("done")).collect())
    }

    /// Runs one stage in a rayon pool of `threads` workers, holding the stage's lock, and writes
    /// its `result.json`; `None` when stopped.
    fn execute(
        &self,
        shared: &Shared,
        name: &str,
        label: &str,
        job: Job,
        threads: usize,
        bar: bool,
    ) -> Result<Option<StageRecord>> {
        if self.control.should_stop(label, 0) {
            return Ok(None);
        }
        let dir = self.dir(name);
        std::fs::create_dir_all(&dir).map_err(|source| TrainError::Io {
            path: dir.clone(),
            source,
        })?;
        let _lock = super::stage_lock::acquire(&dir)?;
        // Another process may have finished the stage since this walk looked.
        if let Some(rec) = read_stage_result(&dir, &self.cfg)? {
            return Ok(Some(rec));
        }
        let seed = stage_seed(self.cfg.seed, label);
        let mut env = StageEnv {
            name: name.into(),
            label: label.into(),
            dir: dir.clone(),
            seed,
            shared,
            control: &self.control,
            progress: StageProgress::new(&self.progress, name, bar),
        };
        env.progress.message("start");
        let t0 = Instant::now();
        let ran = with_threads(threads, |par| job(&mut env, par))??;
        let Ran::Done(result) = ran else {
            env.progress.message("stopped");
            return Ok(None);
        };
        let rec = StageRecord {
            name: name.into(),
            seed,
            wall_s: t0.elapsed().as_secs_f64(),
            result,
        };
        write_stage_result(&dir, &self.cfg, &rec)?;
        env.progress.message(&format!(
            "done in {:.1} s: {}",
            rec.wall_s,
            rec.result.summary()
        ));
        Ok(Some(rec))
    }
}
