//! What a running stage is told from outside: stop (a test's stop point, or another stage that was
//! stopped), and where its progress goes.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use crate::train::{IterationMetrics, Progress};

/// Where an in-process pipeline stops early, as if killed there (for tests): when the stage
/// labelled `stage` (its folder name without the `NNN-` number, e.g. `gigsl2-specialist-01`) has
/// completed `iteration` iterations (the geometry stage counts autoencoder epochs);
/// `iteration = 0` stops before the stage starts. Iterations
/// after the stage's last checkpoint are lost, as in a kill; every stage running at the time stops
/// after its current iteration.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StopAt {
    /// The stage's label.
    pub stage: String,
    /// Iterations of that stage after which the run stops.
    pub iteration: usize,
}

/// The stop signal shared by every stage of one call.
#[derive(Debug, Default)]
pub(crate) struct Control {
    stop_at: Option<StopAt>,
    stopped: AtomicBool,
}

impl Control {
    /// A signal that stops at `stop_at`, if given.
    pub(crate) fn new(stop_at: Option<StopAt>) -> Self {
        Control {
            stop_at,
            stopped: AtomicBool::new(false),
        }
    }

    /// True when the run must stop now: the stop point is reached at iteration `iteration` of
    /// stage `label`, or was reached earlier by any stage.
    pub(crate) fn should_stop(&self, label: &str, iteration: usize) -> bool {
        if self
            .stop_at
            .as_ref()
            .is_some_and(|s| s.stage == label && iteration >= s.iteration)
        {
            self.stopped.store(true, Ordering::SeqCst);
        }
        self.stopped()
    }

    /// True once any stage has stopped the run.
    pub(crate) fn stopped(&self) -> bool {
        self.stopped.load(Ordering::SeqCst)
    }
}

/// A stage's view of the run's [`Progress`]: messages are prefixed with the stage name; iteration
/// updates pass through only when the stage runs alone (`bar`), so parallel specialists do not
/// fight over one progress bar.
pub(crate) struct StageProgress<'a, 'p> {
    inner: &'a Mutex<&'p mut dyn Progress>,
    name: String,
    bar: bool,
}

impl<'a, 'p> StageProgress<'a, 'p> {
    /// The view of stage `name`; `bar`: pass iteration updates through.
    pub(crate) fn new(inner: &'a Mutex<&'p mut dyn Progress>, name: &str, bar: bool) -> Self {
        StageProgress {
            inner,
            name: name.into(),
            bar,
        }
    }

    fn with(&self, f: impl FnOnce(&mut dyn Progress)) {
        let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        f(&mut **g);
    }
}

impl Progress for StageProgress<'_, '_> {
    fn start(&mut self, first: usize, total: usize) {
        if self.bar {
            self.with(|p| p.start(first, total));
        }
    }
    fn iteration(&mut self, m: &IterationMetrics) {
        if self.bar {
            self.with(|p| p.iteration(m));
        }
    }
    fn message(&mut self, text: &str) {
        let line = format!("{}: {text}", self.name);
        self.with(|p| p.message(&line));
    }
}
