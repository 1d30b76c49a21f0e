//! `unidex fpm-moe`: the mixture of experts (UniDexFPM sec. IV-A, Table II) — each goal routed to
//! its cluster's expert — evaluated by the mean action on the clusters' goals, beside a single
//! expert (SE) on the same goals and placements.
//!
//! Every expert is a finished `unidex fpm` run on one cluster of the same `goals.json` and
//! `assignment.json`. The evaluation uses the placement seeds of an expert run's own final
//! evaluation (10^6, 10^6 + 1, …), so on the training goals the mixture's figure of cluster k is
//! the one in expert k's `eval.json` (when `eval_episodes` and the region agree), and the SE
//! meets exactly the same episodes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::arm::ArmModel;
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::Split;
use unidex_sim::tasks::fpm::{FpmEnvConfig, FPM_ACTION_DIM, FPM_OBS_DIM};

use super::expert::FpmRunner;
use super::run::{load_tasks_of_split, ClusterSet, FpmConfig, FINAL_EVAL_SEED};
use crate::nn::load_checkpoint;
use crate::ppo::{ActorCritic, RunningNorm};
use crate::train::run_dir::{numbered_folders, write_atomic};
use crate::train::with_threads;
use crate::{Result, TrainError};

/// The config of `unidex fpm-moe` (TOML).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoeConfig {
    /// The run folder of each cluster's expert, keyed by the cluster number (`"2" = "runs/c2"`).
    pub experts: BTreeMap<String, PathBuf>,
    /// A single expert's run folder, evaluated on the same goals (the paper's SE); optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub single: Option<PathBuf>,
    /// The splits evaluated (`train`, `test_seen_category`, `test_unseen_category`). Default
    /// `["train"]` (Table II is on the training goals).
    #[serde(default = "train_only")]
    pub splits: Vec<Split>,
    /// Mean-action episodes per goal. Default 20.
    #[serde(default = "twenty")]
    pub eval_episodes: usize,
    /// Half extents (m) of the placements around the table centre; default: the experts'
    /// `eval_object_region` (else their env's `object_region`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_object_region: Option<[f32; 2]>,
    /// Worker threads. Default 2 (the result does not depend on it).
    #[serde(default = "two")]
    pub threads: usize,
}

fn train_only() -> Vec<Split> {
    vec![Split::Train]
}
fn twenty() -> usize {
    20
}
fn two() -> usize {
    2
}

fn bad(source: &str, field: &str, message: String) -> TrainError {
    TrainError::Config {
        source_name: source.into(),
        field: field.into(),
        message,
    }
}

impl MoeConfig {
    /// Parses and checks a config; errors name the file and the field.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let cfg: MoeConfig =
            toml::from_str(text).map_err(|e| bad(source, "(toml)", e.to_string()))?;
        if cfg.experts.is_empty() {
            return Err(bad(
                source,
                "experts",
                "expected at least one expert".into(),
            ));
        }
        if let Some(k) = cfg.experts.keys().find(|k| k.parse::<usize>().is_err()) {
            return Err(bad(
                source,
                &format!("experts.{k}"),
                "expected a cluster number as the key".into(),
            ));
        }
        if cfg.splits.is_empty() {
            return Err(bad(source, "splits", "expected at least one split".into()));
        }
        if cfg.eval_episodes == 0 {
            return Err(bad(source, "eval_episodes", "expected at least 1".into()));
        }
        if cfg.threads == 0 {
            return Err(bad(source, "threads", "expected at least 1".into()));
        }
        Ok(cfg)
    }

    /// Reads and checks a config file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        Self::from_toml_str(&crate::error::read_text(path)?, &path.display().to_string())
    }
}

/// A trained expert: its run's config and its policy at the run's last iteration.
pub struct FpmExpert {
    /// The run folder.
    pub run: PathBuf,
    /// The run's config (`config.toml`).
    pub cfg: FpmConfig,
    /// The policy (mean action) with its observation normaliser.
    pub ac: ActorCritic,
}

impl FpmExpert {
    /// Loads a finished run: its newest checkpoint must be its last iteration.
    pub fn load(run: &Path) -> Result<Self> {
        let cfg_path = run.join("config.toml");
        let source = cfg_path.display().to_string();
        let cfg = FpmConfig::from_toml_str(&crate::error::read_text(&cfg_path)?, &source)?;
        let ckpts = run.join("checkpoints");
        let last = numbered_folders(&ckpts, "iter-")?.last().copied();
        if last != Some(cfg.iterations) {
            return Err(TrainError::RunDir {
                path: run.to_path_buf(),
                message: format!(
                    "not a finished expert run: newest checkpoint {}, expected iteration {}",
                    last.map_or("none".into(), |i| i.to_string()),
                    cfg.iterations
                ),
            });
        }
        let dir = ckpts.join(format!("iter-{:06}", cfg.iterations));
        let ac = Self::policy_at(&cfg, &dir)?;
        Ok(FpmExpert {
            run: run.to_path_buf(),
            cfg,
            ac,
        })
    }

    /// The policy of checkpoint folder `dir` of a run of `cfg`: its networks, its observation
    /// normaliser and, when the run normalised values, its value normaliser (from `state.json`).
    pub fn policy_at(cfg: &FpmConfig, dir: &Path) -> Result<ActorCritic> {
        let mut init = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut ac = ActorCritic::new(FPM_OBS_DIM, FPM_ACTION_DIM, &cfg.ppo, &mut init);
        load_checkpoint(&dir.join("model.safetensors"), &mut ac, None)?;
        let sp = dir.join("state.json");
        let state: serde_json::Value = serde_json::from_str(&crate::error::read_text(&sp)?)
            .map_err(|e| TrainError::RunDir {
                path: sp.clone(),
                message: format!("not an FPM expert state: {e}"),
            })?;
        ac.norm = serde_json::from_value::<RunningNorm>(state["norm"].clone()).map_err(|e| {
            TrainError::RunDir {
                path: sp.clone(),
                message: format!("field `norm`: {e}"),
            }
        })?;
        if !state["value_norm"].is_null() {
            ac.value_norm = Some(
                serde_json::from_value::<RunningNorm>(state["value_norm"].clone()).map_err(
                    |e| TrainError::RunDir {
                        path: sp.clone(),
                        message: format!("field `value_norm`: {e}"),
                    },
                )?,
            );
        }
        Ok(ac)
    }
}

/// One cluster's row of one split: goals, episodes, and the successes of the mixture (its
/// expert) and of the single expert.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MoeRow {
    /// The cluster.
    pub cluster: usize,
    /// Its goals in this split.
    pub goals: usize,
    /// Episodes (goals × `eval_episodes`).
    pub episodes: usize,
    /// Successes of the cluster's expert.
    pub moe_successes: usize,
    /// Successes of the single expert, if one was given.
    pub single_successes: Option<usize>,
}

/// The rows of one split and their totals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MoeSplit {
    /// The split.
    pub split: Split,
    /// One row per cluster with goals in this split.
    pub clusters: Vec<MoeRow>,
    /// The mixture's success rate over all of them.
    pub moe_success_rate: f64,
    /// The single expert's, if one was given.
    pub single_success_rate: Option<f64>,
}

fn cluster_of(expert: &FpmExpert, key: usize) -> Result<usize> {
    match &expert.cfg.cluster {
        Some(ClusterSet::One(k)) if *k == key && expert.cfg.clusters.is_some() => Ok(*k),
        other => Err(TrainError::RunDir {
            path: expert.run.join("config.toml"),
            message: format!(
                "the expert of cluster {key} must be trained on `cluster = {key}` of an \
                 assignment.json; its config has {other:?}"
            ),
        }),
    }
}

/// Evaluates the mixture of `cfg` (and its single expert) into `out` (`moe.json`, `moe.md`);
/// returns the splits' figures.
pub fn run_moe(cfg: &MoeConfig, source: &str, out: &Path) -> Result<Vec<MoeSplit>> {
    let mut experts = Vec::new();
    for (key, run) in &cfg.experts {
        let e = FpmExpert::load(run)?;
        let k = cluster_of(&e, key.parse().expect("checked in from_toml_str"))?;
        experts.push((k, e));
    }
    let mut single = cfg.single.as_deref().map(FpmExpert::load).transpose()?;
    let first = &experts[0].1;
    let same = |other: &FpmExpert, field: &str, ok: bool| -> Result<()> {
        if ok {
            Ok(())
        } else {
            Err(bad(
                source,
                "experts",
                format!(
                    "`{field}` of {} differs from that of {}: the experts must share goals, \
                     clusters and env",
                    other.run.display(),
                    first.run.display()
                ),
            ))
        }
    };
    for e in experts.iter().map(|(_, e)| e).chain(single.iter()) {
        same(e, "goals", e.cfg.goals == first.cfg.goals)?;
        same(e, "env", e.cfg.env == first.cfg.env)?;
        same(
            e,
            "library_seed",
            e.cfg.library_seed == first.cfg.library_seed
                && e.cfg.instances_per_category == first.cfg.instances_per_category,
        )?;
    }
    for (_, e) in &experts {
        same(e, "clusters", e.cfg.clusters == first.cfg.clusters)?;
    }
    let own = first.cfg.eval_env();
    let env = FpmEnvConfig {
        object_region: cfg.eval_object_region.unwrap_or(own.object_region),
        ..own
    };
    env.validate()
        .map_err(|e| bad(source, "eval_object_region", e.to_string()))?;
    let hand = Arc::new(HandModel::from_urdf_file(&asset_path(&env.hand_urdf))?);
    let arm = Arc::new(ArmModel::from_urdf_file(&asset_path(&env.arm_urdf))?);
    let n_envs = first.cfg.ppo.num_envs.max(1);
    let mut runner = FpmRunner::build(&env, &hand, &arm, n_envs, 0)?;
    let splits = with_threads(cfg.threads, |par| -> Result<Vec<MoeSplit>> {
        let mut splits = Vec::new();
        for &split in &cfg.splits {
            let mut rows = Vec::new();
            for (k, expert) in &mut experts {
                let tasks =
                    load_tasks_of_split(&expert.cfg, &expert.run.display().to_string(), split)?;
                if tasks.is_empty() {
                    continue;
                }
                let m = runner.evaluate(
                    &mut expert.ac,
                    &tasks,
                    cfg.eval_episodes,
                    FINAL_EVAL_SEED,
                    par,
                )?;
                let s = match single.as_mut() {
                    Some(se) => Some(
                        runner
                            .evaluate(&mut se.ac, &tasks, cfg.eval_episodes, FINAL_EVAL_SEED, par)?
                            .total_successes(),
                    ),
                    None => None,
                };
                println!(
                    "{split:?} cluster {k}: {} goals, mixture {}/{}{}",
                    tasks.len(),
                    m.total_successes(),
                    m.total_episodes(),
                    s.map_or(String::new(), |s| format!(
                        ", single expert {s}/{}",
                        m.total_episodes()
                    ))
                );
                rows.push(MoeRow {
                    cluster: *k,
                    goals: tasks.len(),
                    episodes: m.total_episodes(),
                    moe_successes: m.total_successes(),
                    single_successes: s,
                });
            }
            let n = rows.iter().map(|r| r.episodes).sum::<usize>().max(1) as f64;
            let moe = rows.iter().map(|r| r.moe_successes).sum::<usize>() as f64 / n;
            let se = single.as_ref().map(|_| {
                rows.iter()
                    .filter_map(|r| r.single_successes)
                    .sum::<usize>() as f64
                    / n
            });
            splits.push(MoeSplit {
                split,
                clusters: rows,
                moe_success_rate: moe,
                single_success_rate: se,
            });
        }
        Ok(splits)
    })??;
    std::fs::create_dir_all(out).map_err(|e| TrainError::Io {
        path: out.to_path_buf(),
        source: e,
    })?;
    let json = serde_json::json!({
        "config": cfg,
        "episodes_per_goal": cfg.eval_episodes,
        "object_region": env.object_region,
        "splits": splits,
    });
    write_atomic(
        &out.join("moe.json"),
        serde_json::to_string_pretty(&json)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    write_atomic(&out.join("moe.md"), moe_markdown(cfg, &splits).as_bytes())?;
    Ok(splits)
}

fn pct(ok: usize, n: usize) -> String {
    format!("{:.1}% ({ok}/{n})", 100.0 * ok as f64 / n.max(1) as f64)
}

/// The table of `moe.md`: per split, each cluster's mixture and single-expert success.
pub fn moe_markdown(cfg: &MoeConfig, splits: &[MoeSplit]) -> String {
    let mut md = format!(
        "# Mixture of experts against a single expert (UniDexFPM Table II)\n\nMean action, {} \
         placements per goal (seeds 10^6, 10^6 + 1, …); each goal routed to its cluster's \
         expert. Single expert: {}.\n",
        cfg.eval_episodes,
        cfg.single
            .as_ref()
            .map_or("none given".into(), |p| p.display().to_string())
    );
    for s in splits {
        md += &format!(
            "\n## {:?}\n\n| cluster | goals | mixture (its expert) | single expert |\n|---:|---:|---:|---:|\n",
            s.split
        );
        let (mut ok, mut se, mut n, mut goals) = (0, 0, 0, 0);
        for r in &s.clusters {
            md += &format!(
                "| {} | {} | {} | {} |\n",
                r.cluster,
                r.goals,
                pct(r.moe_successes, r.episodes),
                r.single_successes
                    .map_or("–".into(), |k| pct(k, r.episodes))
            );
            ok += r.moe_successes;
            se += r.single_successes.unwrap_or(0);
            n += r.episodes;
            goals += r.goals;
        }
        md += &format!(
            "| all | {goals} | {} | {} |\n",
            pct(ok, n),
            if cfg.single.is_some() {
                pct(se, n)
            } else {
                "–".into()
            }
        );
    }
    md
}
