//! Snapshot selection (`train.select_every`): the policy a run reports is the best of its
//! validated snapshots, not whatever the last update left.
//!
//! One task under the mean action is one repeated episode, and its success swings from one
//! checkpoint to the next (the one-task recipe's seed 7 with the switched floor: 60% of the
//! evaluation's 100 jittered starts at iteration 1,900, 15% at 1,950; docs/results.md). So every
//! `select_every` iterations from `select_from` on, and after the last iteration, the mean-action
//! policy runs `select_episodes` validation episodes ([`TaskSetConfig::validation_set`]: the
//! training tasks in turn, starts jittered from their own stream, never one of the evaluation's),
//! and the snapshot with the most successes at the last step (the later one on ties) is kept in
//! `RUN/best/iter-NNNNNN/` (weights, normaliser and `state.json` as in a checkpoint, without Adam,
//! and `validation.json`). The final evaluation, `unidex eval`, `export` and the students read
//! that snapshot ([`RunDir::load_policy`]).
//!
//! Validation reads the policy and never touches the training: no RNG draw, no normaliser update,
//! no env of the training runner, so a run with selection trains bit-identically to one without.
//! The choice is a maximum over a total order (successes, then iteration), so a resumed run that
//! re-validates snapshots the killed one had validated (a kill between the best snapshot and the
//! next checkpoint) ends with the same choice. Validation episodes are control steps too: they
//! are counted apart from the training's ([`validation_env_steps`]).
//!
//! [`TaskSetConfig::validation_set`]: crate::tasks::TaskSetConfig::validation_set

use std::path::{Path, PathBuf};
use std::sync::Arc;

use faer::Par;
use serde::{Deserialize, Serialize};
use unidex_sim::hand::HandModel;

use super::run_dir::{commit_folder, write_atomic, RunDir, TrainState};
use super::TrainConfig;
use crate::nn::{save_checkpoint, Adam};
use crate::ppo::ActorCritic;
use crate::runner::{EnvRunner, MeanAction};
use crate::tasks::TaskSet;
use crate::{Result, TrainError};

/// The folder of the selected snapshot inside a run folder.
pub const BEST_DIR: &str = "best";
/// The validation record inside the selected snapshot's folder.
pub const VALIDATION_FILE: &str = "validation.json";

/// One validated snapshot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Validation {
    /// Iterations completed when the snapshot was taken.
    pub iteration: usize,
    /// Training control steps collected by then (validation steps not included).
    pub env_steps: u64,
    /// Validation episodes run.
    pub episodes: usize,
    /// Of those, successful at the last step (the figure selection maximises).
    pub successes: usize,
    /// Of those, successful at some step (sticky; informational).
    pub sticky_successes: usize,
}

impl Validation {
    /// `successes / episodes`.
    pub fn success_rate(&self) -> f64 {
        self.successes as f64 / self.episodes.max(1) as f64
    }

    /// The order selection maximises: successes, then the later iteration.
    fn key(&self) -> (usize, usize) {
        (self.successes, self.iteration)
    }
}

/// Whether the snapshot after `iteration` iterations is validated: selection on, past the warm
/// start, and `iteration` the last one or a multiple of `select_every` from `select_from` on.
pub fn due(cfg: &TrainConfig, iteration: usize) -> bool {
    let l = &cfg.train;
    let warm = if cfg.warm_start.enabled() {
        cfg.warm_start.rounds * cfg.iterations_per_episode()
    } else {
        0
    };
    l.select_every > 0
        && iteration > warm
        && (iteration == l.iterations
            || (iteration >= l.select_from && iteration.is_multiple_of(l.select_every)))
}

/// Control steps of the validation episodes run in the first `iteration` iterations.
pub fn validation_env_steps(cfg: &TrainConfig, iteration: usize) -> u64 {
    let validations = (1..=iteration).filter(|&k| due(cfg, k)).count() as u64;
    validations * cfg.train.select_episodes as u64 * cfg.env.episode_length as u64
}

/// The selection of one run: its validation episodes and the best snapshot so far.
pub struct Selection {
    set: TaskSet,
    best: Option<Validation>,
}

impl Selection {
    /// The selection of the run in `run` with `cfg`, or `None` when `train.select_every` is 0.
    /// Resumed, it continues from the best snapshot on disk; a fresh run removes a stale one.
    pub fn open(
        run: &RunDir,
        cfg: &TrainConfig,
        train_set: &TaskSet,
        resume: bool,
    ) -> Result<Option<Self>> {
        if cfg.train.select_every == 0 {
            return Ok(None);
        }
        let best = if resume {
            load_best(run)?.map(|(v, _)| v)
        } else {
            let dir = run.root.join(BEST_DIR);
            if dir.exists() {
                std::fs::remove_dir_all(&dir).map_err(|source| TrainError::Io {
                    path: dir.clone(),
                    source,
                })?;
            }
            None
        };
        Ok(Some(Selection {
            set: cfg
                .tasks
                .validation_set(train_set, cfg.train.select_episodes),
            best,
        }))
    }

    /// The best snapshot so far.
    pub fn best(&self) -> Option<Validation> {
        self.best
    }

    /// Runs the validation episodes with the mean action of `ac` (its geometry features from
    /// `encoder` when the run has one) and keeps the snapshot in `run` when it beats the best;
    /// `state` is what its `state.json` holds, `adam` the optimiser its weights file also keeps
    /// (a pipeline stage's snapshot, which the next stage may continue; `None`: weights only).
    /// Returns the validation.
    #[allow(clippy::too_many_arguments)]
    pub fn validate(
        &mut self,
        run: &RunDir,
        cfg: &TrainConfig,
        ac: &mut ActorCritic,
        adam: Option<&Adam>,
        encoder: Option<&mut crate::geometry::PointCloudAe>,
        model: Arc<HandModel>,
        state: &TrainState,
        par: Par,
    ) -> Result<Validation> {
        if let Some(ae) = encoder {
            if self.set.features.is_none() {
                self.set.features = Some(super::task_features(
                    ae,
                    cfg,
                    model.clone(),
                    &self.set,
                    par,
                )?);
            }
        }
        let n = cfg.eval_envs();
        let mut runner = EnvRunner::new(n.min(self.set.tasks.len()), &cfg.env, model);
        let (st, _) = runner.evaluate_tasks(&mut MeanAction { ac, par }, &self.set)?;
        let v = Validation {
            iteration: state.iteration,
            env_steps: state.env_steps,
            episodes: st.episodes,
            successes: st.successes,
            sticky_successes: st.sticky_successes,
        };
        self.offer(run, cfg, ac, adam, state, v)?;
        Ok(v)
    }

    /// Keeps `ac` (with `state`) as the selected snapshot in `run` when `v`, its validation, beats
    /// the best so far (more successes, or as many at a later iteration); returns whether it did.
    /// The folder is replaced complete-or-absent. A kept snapshot always has a later iteration
    /// than the one it replaces, except where a resumed run re-validates iterations before a
    /// best snapshot the killed run had kept, and those cannot beat it (that run had validated
    /// them before it), so the folder pruning (newest iteration kept) never drops the new one.
    pub fn offer(
        &mut self,
        run: &RunDir,
        cfg: &TrainConfig,
        ac: &ActorCritic,
        adam: Option<&Adam>,
        state: &TrainState,
        v: Validation,
    ) -> Result<bool> {
        if self.best.is_some_and(|b| v.key() <= b.key()) {
            return Ok(false);
        }
        save_best(run, ac, adam, state, cfg, &v)?;
        self.best = Some(v);
        Ok(true)
    }
}

fn save_best(
    run: &RunDir,
    ac: &ActorCritic,
    adam: Option<&Adam>,
    state: &TrainState,
    cfg: &TrainConfig,
    v: &Validation,
) -> Result<PathBuf> {
    let threads = rayon::current_num_threads();
    let name = format!("iter-{:06}", v.iteration);
    commit_folder(&run.root.join(BEST_DIR), &name, 1, &|tmp| {
        save_checkpoint(&tmp.join("model.safetensors"), ac, adam, cfg, threads)?;
        let json = serde_json::to_vec_pretty(state).expect("state serialises");
        write_atomic(&tmp.join("state.json"), &json)?;
        let json = serde_json::to_vec_pretty(v).expect("validation serialises");
        write_atomic(&tmp.join(VALIDATION_FILE), &json)
    })
}

/// The selected snapshot of the run in `run` and its folder, if one was kept.
pub fn load_best(run: &RunDir) -> Result<Option<(Validation, PathBuf)>> {
    let parent = run.root.join(BEST_DIR);
    let Some(&i) = super::run_dir::numbered_folders(&parent, "iter-")?.last() else {
        return Ok(None);
    };
    let dir = run.best_path(i);
    Ok(Some((read_validation(&dir)?, dir)))
}

fn read_validation(dir: &Path) -> Result<Validation> {
    let p = dir.join(VALIDATION_FILE);
    let bytes = std::fs::read(&p).map_err(|source| TrainError::Io {
        path: p.clone(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
        path: p,
        message: format!(
            "not a validation record (iteration, env_steps, episodes, successes, sticky_successes): {e}"
        ),
    })
}

/// The line the evaluation's markdown gets about the selected policy.
pub fn selection_note(v: &Validation, validation_steps: u64) -> String {
    format!(
        "\npolicy: the snapshot of iteration {} ({} training env steps), selected by its mean-action \
         success on {} validation episodes of the training tasks ({}/{}, {:.1}%; starts jittered \
         apart from the evaluation's; {} validation env steps in the run).\n",
        v.iteration,
        v.env_steps,
        v.episodes,
        v.successes,
        v.episodes,
        100.0 * v.success_rate(),
        validation_steps
    )
}
