//! The stage manifest `RUN_DIR/pipeline.json` (which stages are done, with their results) and each
//! stage's own `result.json`, both written atomically; and the config identity a resumed pipeline
//! must match.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::ClusterChoice;
use crate::train::run_dir::{io, write_atomic};
use crate::train::{SplitResult, TrainConfig};
use crate::{Result, TrainError};

/// `format` of `pipeline.json`.
pub const MANIFEST_FORMAT: &str = "unidex-pipeline";
/// `format` of a stage's `result.json`.
pub const STAGE_FORMAT: &str = "unidex-stage";
/// Version of both files; other versions are refused.
pub const MANIFEST_VERSION: u32 = 1;

/// What a PPO stage (a curriculum level or a specialist) did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoResult {
    /// Training tasks it ran on.
    pub tasks: usize,
    /// PPO iterations run; its final checkpoint is `checkpoints/iter-<iterations>`.
    pub iterations: usize,
    /// Control steps collected.
    pub env_steps: u64,
    /// True when the saturation rule (or `pipeline.level_validation_target`) ended it before its
    /// budget.
    pub saturated: bool,
    /// Training success over its last window of iterations (`None` if no episode ended there).
    pub last_success: Option<f64>,
    /// With snapshot selection (`train.select_every`), the iteration of the validated snapshot it
    /// hands on (`best/iter-<selected>`, the policy the next stage starts from) and its
    /// mean-action validation success; absent without selection (the last checkpoint is handed on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selected: Option<SelectedSnapshot>,
}

/// The validated snapshot a PPO stage hands on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectedSnapshot {
    /// Iterations completed when it was taken.
    pub iteration: usize,
    /// Its mean-action success on the stage's validation episodes (a fraction).
    pub validation_success: f64,
}

/// What a distillation stage did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DistillResult {
    /// Specialists (teachers) distilled.
    pub teachers: usize,
    /// DAgger iterations run; the student is `checkpoints/iter-<iterations>`.
    pub iterations: usize,
    /// Control steps the student collected.
    pub env_steps: u64,
    /// Mean action term of eq. 1 in the last pass.
    pub action_loss: f64,
    /// Mean value term of eq. 1 in the last pass.
    pub value_loss: f64,
}

/// What a vision stage did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VisionStep {
    /// A vision generalist by cross-modal DAgger (VG_1 from the state generalist, VG_{i+1} from
    /// the vision specialists).
    Distill,
    /// A vision specialist: PPO with the backbone frozen on its cluster's tasks.
    Specialist,
    /// A vision generalist's success on the three splits.
    Eval,
}

/// The outcome of a vision stage ([`StageResult::Vision`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionResult {
    /// Which kind of stage.
    pub step: VisionStep,
    /// DAgger updates or PPO iterations run (0 for an evaluation).
    pub iterations: usize,
    /// Control steps collected (the evaluation's not counted).
    pub env_steps: u64,
    /// Training success of the last episodes (the specialist's or the distilling student's), if
    /// any ended.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_success: Option<f64>,
    /// An evaluation's rows (train, unseen objects, unseen categories); empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub splits: Vec<SplitResult>,
}

/// The outcome of a finished stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StageResult {
    /// The frozen encoder and the `z` of every training task.
    Geometry {
        /// Training tasks encoded.
        tasks: usize,
        /// Feature width.
        latent: usize,
    },
    /// The specialists' clusters.
    Clustering {
        /// The method.
        method: ClusterChoice,
        /// Training tasks per cluster (online assignment).
        sizes: Vec<usize>,
    },
    /// The curriculum's levels.
    Curriculum {
        /// Tasks per level.
        sizes: Vec<usize>,
    },
    /// A PPO stage.
    Ppo(PpoResult),
    /// A DAgger distillation.
    Distill(DistillResult),
    /// A generalist's success on the three splits.
    Eval {
        /// Train, unseen objects of seen categories, unseen categories.
        splits: Vec<SplitResult>,
    },
    /// A stage of the vision student (`[pipeline.vision]`).
    Vision(VisionResult),
}

impl StageResult {
    /// One line for a progress message.
    pub fn summary(&self) -> String {
        let pct = |s: Option<f64>| s.map_or("-".into(), |s| format!("{:.1}%", 100.0 * s));
        match self {
            StageResult::Geometry { tasks, latent } => format!("{latent}-d z of {tasks} tasks"),
            StageResult::Clustering { method, sizes } => {
                format!("{method:?} clusters of {sizes:?} tasks")
            }
            StageResult::Curriculum { sizes } => format!("levels of {sizes:?} tasks"),
            StageResult::Ppo(r) => format!(
                "{} iterations on {} tasks{}, training success {}{}",
                r.iterations,
                r.tasks,
                if r.saturated { " (saturated)" } else { "" },
                pct(r.last_success),
                r.selected.map_or(String::new(), |s| format!(
                    "; hands on iteration {} (validation {})",
                    s.iteration,
                    pct(Some(s.validation_success))
                ))
            ),
            StageResult::Distill(r) => format!(
                "{} DAgger iterations from {} specialists, action loss {:.4}, value loss {:.4}",
                r.iterations, r.teachers, r.action_loss, r.value_loss
            ),
            StageResult::Eval { splits } => splits_summary(splits),
            StageResult::Vision(r) => match r.step {
                VisionStep::Eval => splits_summary(&r.splits),
                VisionStep::Distill => format!(
                    "{} cross-modal DAgger updates, the student's training success {}",
                    r.iterations,
                    pct(r.last_success)
                ),
                VisionStep::Specialist => format!(
                    "{} PPO iterations with the backbone frozen, training success {}",
                    r.iterations,
                    pct(r.last_success)
                ),
            },
        }
    }
}

fn splits_summary(splits: &[SplitResult]) -> String {
    splits
        .iter()
        .map(|s| format!("{} {:.1}%", s.split, 100.0 * s.success_rate))
        .collect::<Vec<_>>()
        .join(", ")
}

/// One finished stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageRecord {
    /// Folder name under `RUN_DIR/stages/` (`NNN-label`).
    pub name: String,
    /// The seed of its random streams.
    pub seed: u64,
    /// Seconds of the process that finished it (a resumed stage counts only its last piece; a PPO
    /// stage's `metrics.jsonl` has `wall_s` summed over every piece); informational.
    pub wall_s: f64,
    /// What it produced.
    pub result: StageResult,
}

/// `RUN_DIR/pipeline.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: String,
    /// [`MANIFEST_VERSION`].
    pub version: u32,
    /// [`config_sha256`] of the config the run was started with.
    pub config_sha256: String,
    /// Finished stages, in stage order.
    pub stages: Vec<StageRecord>,
    /// True once the final generalist is in `RUN_DIR/checkpoints/` and `eval.md` is written.
    pub finished: bool,
    /// Where the run's first stages came from, when it was forked from another run
    /// (`unidex train --fork`); absent for a run that computed every stage itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub forked_from: Option<ForkRecord>,
}

/// The provenance of a forked run's copied stages.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForkRecord {
    /// The source run folder, as given.
    pub run: String,
    /// [`config_sha256`] of the source run's config (the copied stages were made by it).
    pub config_sha256: String,
    /// The first field where the source's config and this run's differ ([`first_difference`];
    /// absent when they are the same config up to threads and workers).
    pub first_difference: Option<String>,
    /// The copied stages, in stage order; every later stage ran in this run.
    pub stages: Vec<String>,
}

/// A stage's `result.json`: its record and the config it was made by.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StageFile {
    format: String,
    version: u32,
    config_sha256: String,
    record: StageRecord,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path, what: &str) -> Result<Option<T>> {
    if !path.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).map_err(io(path))?;
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| TrainError::RunDir {
            path: path.to_path_buf(),
            message: format!("not a valid {what}: {e}"),
        })
}

fn check_format(path: &Path, format: &str, version: u32, want: &str) -> Result<()> {
    if format != want || version != MANIFEST_VERSION {
        return Err(TrainError::RunDir {
            path: path.to_path_buf(),
            message: format!(
                "format {format:?} version {version}, this build reads {want:?} version {MANIFEST_VERSION}"
            ),
        });
    }
    Ok(())
}

impl Manifest {
    /// `RUN_DIR/pipeline.json`.
    pub fn path(root: &Path) -> PathBuf {
        root.join("pipeline.json")
    }

    /// An empty manifest for a run of `cfg`.
    pub fn new(cfg: &TrainConfig) -> Self {
        Manifest {
            format: MANIFEST_FORMAT.into(),
            version: MANIFEST_VERSION,
            config_sha256: config_sha256(cfg),
            stages: Vec::new(),
            finished: false,
            forked_from: None,
        }
    }

    /// The manifest of the run at `root`, if it has one.
    pub fn load(root: &Path) -> Result<Option<Self>> {
        let path = Self::path(root);
        let m: Option<Manifest> = read_json(&path, "pipeline manifest")?;
        if let Some(m) = &m {
            check_format(&path, &m.format, m.version, MANIFEST_FORMAT)?;
        }
        Ok(m)
    }

    /// Writes the manifest (through a temporary file and a rename).
    pub fn save(&self, root: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(self).expect("manifest serialises");
        write_atomic(&Self::path(root), &json)
    }

    /// The record of the stage `name`, if done.
    pub fn get(&self, name: &str) -> Option<&StageRecord> {
        self.stages.iter().find(|s| s.name == name)
    }
}

/// `result.json` in a stage folder.
pub fn stage_file(dir: &Path) -> PathBuf {
    dir.join("result.json")
}

/// Writes a finished stage's `result.json` into its folder `dir` (atomically; the stage's last act).
pub fn write_stage_result(dir: &Path, cfg: &TrainConfig, record: &StageRecord) -> Result<()> {
    let file = StageFile {
        format: STAGE_FORMAT.into(),
        version: MANIFEST_VERSION,
        config_sha256: config_sha256(cfg),
        record: record.clone(),
    };
    let json = serde_json::to_vec_pretty(&file).expect("stage result serialises");
    write_atomic(&stage_file(dir), &json)
}

/// The record in `dir/result.json` when the stage finished there (perhaps run by `unidex stage` in
/// another process); an error if it was made by another config.
pub fn read_stage_result(dir: &Path, cfg: &TrainConfig) -> Result<Option<StageRecord>> {
    let path = stage_file(dir);
    let Some(f) = read_json::<StageFile>(&path, "stage result")? else {
        return Ok(None);
    };
    check_format(&path, &f.format, f.version, STAGE_FORMAT)?;
    if f.config_sha256 != config_sha256(cfg) {
        return Err(TrainError::RunDir {
            path,
            message: "this stage was made by a different config than the run's".into(),
        });
    }
    Ok(Some(f.record))
}

/// The config as it decides results: `threads` and `pipeline.workers` (which only choose how the
/// work is spread over cores) set to 0.
pub fn config_identity(cfg: &TrainConfig) -> TrainConfig {
    let mut c = cfg.clone();
    c.threads = 0;
    if let Some(p) = &mut c.pipeline {
        p.workers = 0;
    }
    c
}

/// sha256 (hex) of the TOML of [`config_identity`].
pub fn config_sha256(cfg: &TrainConfig) -> String {
    Sha256::digest(config_identity(cfg).to_toml().as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The dotted path of the first field (in key order) where the identities of `a` and `b` differ.
pub fn first_difference(a: &TrainConfig, b: &TrainConfig) -> Option<String> {
    fn walk(a: &toml::Value, b: &toml::Value, at: &str) -> Option<String> {
        match (a, b) {
            (toml::Value::Table(x), toml::Value::Table(y)) => {
                let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
                keys.sort();
                keys.dedup();
                keys.into_iter().find_map(|k| {
                    let path = if at.is_empty() {
                        k.clone()
                    } else {
                        format!("{at}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => walk(u, v, &path),
                        _ => Some(path),
                    }
                })
            }
            _ if a == b => None,
            _ => Some(at.to_string()),
        }
    }
    let value = |c: &TrainConfig| {
        toml::Value::try_from(config_identity(c)).expect("TrainConfig serialises to TOML")
    };
    walk(&value(a), &value(b), "")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> TrainConfig {
        let mut c = TrainConfig::from_toml_str("", "x").unwrap();
        c.pipeline = Some(Default::default());
        c
    }

    #[test]
    fn the_identity_ignores_only_how_work_is_spread() {
        let a = cfg();
        let mut b = a.clone();
        b.threads = 7;
        b.pipeline.as_mut().unwrap().workers = 3;
        assert_eq!(config_sha256(&a), config_sha256(&b));
        assert_eq!(first_difference(&a, &b), None);
        b.pipeline.as_mut().unwrap().n_clusters = 10;
        b.ppo.hidden = vec![8];
        assert_ne!(config_sha256(&a), config_sha256(&b));
        assert_eq!(
            first_difference(&a, &b).as_deref(),
            Some("pipeline.n_clusters")
        );
        let mut c = a.clone();
        c.pipeline = None;
        assert_eq!(first_difference(&a, &c).as_deref(), Some("pipeline"));
    }

    #[test]
    fn manifest_and_stage_files_round_trip_and_refuse_another_config() {
        let dir = tempfile::tempdir().unwrap();
        let a = cfg();
        let rec = StageRecord {
            name: "004-level-0".into(),
            seed: 9,
            wall_s: 1.5,
            result: StageResult::Ppo(PpoResult {
                tasks: 1,
                iterations: 4,
                env_steps: 128,
                saturated: true,
                last_success: Some(0.25),
                selected: Some(SelectedSnapshot {
                    iteration: 2,
                    validation_success: 0.5,
                }),
            }),
        };
        let mut m = Manifest::new(&a);
        m.stages.push(rec.clone());
        m.save(dir.path()).unwrap();
        assert_eq!(Manifest::load(dir.path()).unwrap(), Some(m));
        write_stage_result(dir.path(), &a, &rec).unwrap();
        assert_eq!(read_stage_result(dir.path(), &a).unwrap(), Some(rec));
        let mut b = a.clone();
        b.seed = 1;
        let e = read_stage_result(dir.path(), &b).unwrap_err().to_string();
        assert!(
            e.contains("result.json") && e.contains("different config"),
            "{e}"
        );
        std::fs::write(Manifest::path(dir.path()), b"{\"format\": 1").unwrap();
        let e = Manifest::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("pipeline.json"), "{e}");
    }
}
