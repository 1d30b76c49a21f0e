//! The run folder: config, metrics and checkpoints of one training run.
//!
//! ```text
//! RUN_DIR/config.toml                       the config the run was started with
//! RUN_DIR/metrics.jsonl                     one JSON object per PPO iteration
//! RUN_DIR/checkpoints/iter-000050/          one complete checkpoint:
//!     model.safetensors                       actor, critic, log σ and Adam state
//!     state.json                              iteration, counters, normaliser, RNG position
//! RUN_DIR/best/iter-000900/                 the selected snapshot (`train.select_every`): weights,
//!     model.safetensors, state.json           normaliser, state and its validation record
//!     validation.json
//! RUN_DIR/eval.md, eval.json                success per split after the run
//! RUN_DIR/learning_curve.png
//! ```
//!
//! A pipeline run (`[pipeline]` in the config) keeps each stage in `RUN_DIR/stages/NNN-name/` (PPO
//! stages are run folders of this layout themselves) and writes its final generalist to
//! `RUN_DIR/checkpoints/` when it ends, so `load_policy` finds it (see [`crate::pipeline`]).
//!
//! A checkpoint folder is written under a temporary name and renamed when every file in it is on disk,
//! so a killed run leaves only complete checkpoints (and perhaps a `.tmp-` folder, ignored and replaced).

use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::nn::{load_checkpoint, save_checkpoint, Adam};
use crate::ppo::{ActorCritic, LrFloor, RunningNorm};
use crate::train::TrainConfig;
use crate::{Result, TrainError};

/// Format tag of `state.json`.
pub const STATE_FORMAT: &str = "unidex-ppo-state";
/// Version of `state.json`; other versions are refused.
pub const STATE_VERSION: u32 = 1;

/// Position of a ChaCha8 stream, enough to continue it exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RngState {
    /// The 32-byte seed.
    pub seed: [u8; 32],
    /// The stream id.
    pub stream: u64,
    /// The word position (a `u128`, as a decimal string).
    pub word_pos: String,
}

impl RngState {
    /// Captures `rng`.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        RngState {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// Rebuilds the stream at the captured position.
    pub fn restore(&self, path: &Path) -> Result<ChaCha8Rng> {
        use rand::SeedableRng;
        let pos: u128 = self.word_pos.parse().map_err(|_| TrainError::RunDir {
            path: path.to_path_buf(),
            message: "rng.word_pos is not a number".into(),
        })?;
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// The non-tensor part of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// [`STATE_FORMAT`].
    pub format: String,
    /// [`STATE_VERSION`].
    pub version: u32,
    /// PPO iterations completed.
    pub iteration: usize,
    /// Control steps collected so far (summed over envs).
    pub env_steps: u64,
    /// Seconds of training so far (informational; never feeds a result).
    pub wall_s: f64,
    /// The policy's observation normaliser.
    pub norm: RunningNorm,
    /// The critic's return normaliser (`ppo.normalize_value`); absent without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_norm: Option<RunningNorm>,
    /// The run RNG.
    pub rng: RngState,
    /// The PPO learning-rate floor's state (`ppo.lr_min_explore`); absent while untouched.
    #[serde(default, skip_serializing_if = "untouched_floor")]
    pub lr_floor: LrFloor,
}

fn untouched_floor(f: &LrFloor) -> bool {
    *f == LrFloor::default()
}

/// Paths inside a run folder.
#[derive(Clone, Debug)]
pub struct RunDir {
    /// The folder.
    pub root: PathBuf,
}

/// Maps an I/O error on `path` to [`TrainError::Io`] naming it.
pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// The numbers `N` of the folders `parent/{prefix}N` (complete checkpoints; a `.tmp-` folder
/// does not count), ascending; none when `parent` does not exist.
pub fn numbered_folders(parent: &Path, prefix: &str) -> Result<Vec<usize>> {
    if !parent.exists() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for e in std::fs::read_dir(parent).map_err(io(parent))? {
        let e = e.map_err(io(parent))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(n) = name.strip_prefix(prefix).and_then(|n| n.parse().ok()) {
            out.push(n);
        }
    }
    out.sort_unstable();
    Ok(out)
}

/// Writes the checkpoint folder `parent/name` complete-or-absent: `fill` writes its files into a
/// temporary folder, which is renamed into place (replacing an older folder of that name) once
/// every file is on disk. Then keeps only the newest `keep` folders of the same prefix (the name
/// up to its last `-`, followed by a number). Returns the folder.
pub fn commit_folder(
    parent: &Path,
    name: &str,
    keep: usize,
    fill: &dyn Fn(&Path) -> Result<()>,
) -> Result<PathBuf> {
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let fin = parent.join(name);
    let tmp = parent.join(format!(".tmp-{name}"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    fill(&tmp)?;
    if fin.exists() {
        std::fs::remove_dir_all(&fin).map_err(io(&fin))?;
    }
    std::fs::rename(&tmp, &fin).map_err(io(&fin))?;
    if let Ok(f) = std::fs::File::open(parent) {
        let _ = f.sync_all();
    }
    let prefix = &name[..name.rfind('-').map_or(0, |i| i + 1)];
    let all = numbered_folders(parent, prefix)?;
    for &old in all.iter().take(all.len().saturating_sub(keep)) {
        let width = name.len() - prefix.len();
        let p = parent.join(format!("{prefix}{old:0width$}"));
        std::fs::remove_dir_all(&p).map_err(io(&p))?;
    }
    Ok(fin)
}

impl RunDir {
    /// The run folder at `root` (not created).
    pub fn new(root: &Path) -> Self {
        RunDir {
            root: root.to_path_buf(),
        }
    }

    /// `config.toml`.
    pub fn config_path(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    /// `metrics.jsonl`.
    pub fn metrics_path(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }

    fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }

    /// The folder of the checkpoint after `iteration` iterations.
    pub fn checkpoint_path(&self, iteration: usize) -> PathBuf {
        self.checkpoints().join(format!("iter-{iteration:06}"))
    }

    /// The folder of the selected snapshot taken after `iteration` iterations
    /// (`train.select_every`; [`super::selection`]).
    pub fn best_path(&self, iteration: usize) -> PathBuf {
        self.root
            .join(super::selection::BEST_DIR)
            .join(format!("iter-{iteration:06}"))
    }

    /// Iterations of every complete checkpoint, ascending.
    pub fn checkpoint_iterations(&self) -> Result<Vec<usize>> {
        numbered_folders(&self.checkpoints(), "iter-")
    }

    /// The config the run was started with.
    pub fn load_config(&self) -> Result<TrainConfig> {
        TrainConfig::from_toml_file(&self.config_path())
    }

    /// Creates the folder and writes `config.toml` (atomically).
    pub fn init(&self, cfg: &TrainConfig) -> Result<()> {
        std::fs::create_dir_all(&self.root).map_err(io(&self.root))?;
        write_atomic(&self.config_path(), cfg.to_toml().as_bytes())
    }

    /// Writes a complete checkpoint for `state.iteration` and deletes all but the newest `keep`.
    pub fn save(
        &self,
        ac: &ActorCritic,
        adam: &Adam,
        state: &TrainState,
        cfg: &TrainConfig,
        keep: usize,
    ) -> Result<PathBuf> {
        self.save_with(ac, adam, state, cfg, keep, &|_| Ok(()))
    }

    /// [`RunDir::save`], with `extra` writing more files into the checkpoint folder (it is given the
    /// temporary folder) before the folder is renamed into place, so they are part of the same
    /// complete-or-absent checkpoint (the distillation stage keeps its DAgger buffer there).
    pub fn save_with(
        &self,
        ac: &ActorCritic,
        adam: &Adam,
        state: &TrainState,
        cfg: &TrainConfig,
        keep: usize,
        extra: &dyn Fn(&Path) -> Result<()>,
    ) -> Result<PathBuf> {
        let threads = rayon::current_num_threads();
        let name = format!("iter-{:06}", state.iteration);
        commit_folder(&self.checkpoints(), &name, keep, &|tmp| {
            save_checkpoint(&tmp.join("model.safetensors"), ac, Some(adam), cfg, threads)?;
            let json = serde_json::to_vec_pretty(state).expect("state serialises");
            write_atomic(&tmp.join("state.json"), &json)?;
            extra(tmp)
        })
    }

    /// Loads the checkpoint folder `dir` into `ac` (and `adam`); returns its state.
    pub fn load_from(
        dir: &Path,
        ac: &mut ActorCritic,
        adam: Option<&mut Adam>,
    ) -> Result<TrainState> {
        load_checkpoint(&dir.join("model.safetensors"), ac, adam)?;
        let sp = dir.join("state.json");
        let bytes = std::fs::read(&sp).map_err(io(&sp))?;
        let state: TrainState = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
            path: sp.clone(),
            message: format!("not a valid training state: {e}"),
        })?;
        if state.format != STATE_FORMAT || state.version != STATE_VERSION {
            return Err(TrainError::RunDir {
                path: sp,
                message: format!(
                    "format {:?} version {}, this build reads {STATE_FORMAT:?} version {STATE_VERSION}",
                    state.format, state.version
                ),
            });
        }
        if state.norm.mean.len() != ac.obs_dim() || state.norm.var.len() != ac.obs_dim() {
            return Err(TrainError::RunDir {
                path: sp,
                message: format!(
                    "norm has {} features, the network reads {}",
                    state.norm.mean.len(),
                    ac.obs_dim()
                ),
            });
        }
        ac.norm = state.norm.clone();
        // A critic trained with value normalisation is read with it, whatever the loading config
        // says; a checkpoint without it keeps the (identity) normaliser of a fresh model.
        if let Some(vn) = &state.value_norm {
            ac.value_norm = Some(vn.clone());
        }
        Ok(state)
    }

    /// Loads the newest complete checkpoint, if any, into `ac` and `adam`; returns its state and folder.
    pub fn restore_latest(
        &self,
        ac: &mut ActorCritic,
        adam: &mut Adam,
    ) -> Result<Option<(TrainState, PathBuf)>> {
        match self.latest()? {
            Some(dir) => Ok(Some((Self::load_from(&dir, ac, Some(adam))?, dir))),
            None => Ok(None),
        }
    }

    /// The newest complete checkpoint folder, if any.
    pub fn latest(&self) -> Result<Option<PathBuf>> {
        Ok(self
            .checkpoint_iterations()?
            .last()
            .map(|&i| self.checkpoint_path(i)))
    }

    /// The run's config and its policy (normaliser included): the selected snapshot
    /// (`RUN/best/`, [`super::selection`]) when the run selects one and has validated one, else
    /// the newest complete checkpoint.
    pub fn load_policy(&self) -> Result<(TrainConfig, ActorCritic, TrainState)> {
        let cfg = self.load_config()?;
        if cfg.train.select_every > 0 {
            if let Some((_, dir)) = super::selection::load_best(self)? {
                let (mut ac, _) = crate::train::fresh_model(&cfg);
                let state = Self::load_from(&dir, &mut ac, None)?;
                return Ok((cfg, ac, state));
            }
        }
        let dir = self.latest()?.ok_or_else(|| TrainError::RunDir {
            path: self.root.clone(),
            message: if cfg.pipeline.is_some() {
                "the pipeline has not finished: its final generalist is written to checkpoints/ \
                 at the end (continue it with `unidex train --resume`)"
                    .into()
            } else {
                "holds no complete checkpoint (has `unidex train` run here?)".into()
            },
        })?;
        let (mut ac, _) = crate::train::fresh_model(&cfg);
        let state = Self::load_from(&dir, &mut ac, None)?;
        Ok((cfg, ac, state))
    }

    /// Appends one JSON line to `metrics.jsonl`.
    pub fn append_metrics(&self, line: &serde_json::Value) -> Result<()> {
        use std::io::Write;
        let p = self.metrics_path();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .map_err(io(&p))?;
        writeln!(f, "{line}").map_err(io(&p))
    }

    /// Every metrics line (unparseable lines, e.g. a torn last line after a kill, are skipped).
    pub fn read_metrics(&self) -> Result<Vec<serde_json::Value>> {
        let p = self.metrics_path();
        if !p.exists() {
            return Ok(Vec::new());
        }
        let text = std::fs::read_to_string(&p).map_err(io(&p))?;
        Ok(text
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect())
    }

    /// Keeps only the metrics lines of iterations `<= iteration` (after resuming from that checkpoint).
    pub fn truncate_metrics(&self, iteration: usize) -> Result<()> {
        let kept: Vec<String> = self
            .read_metrics()?
            .into_iter()
            .filter(|v| {
                v["iteration"]
                    .as_u64()
                    .is_some_and(|i| i as usize <= iteration)
            })
            .map(|v| v.to_string())
            .collect();
        let mut text = kept.join("\n");
        if !text.is_empty() {
            text.push('\n');
        }
        write_atomic(&self.metrics_path(), text.as_bytes())
    }
}
