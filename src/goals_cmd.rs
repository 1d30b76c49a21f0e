//! `unidex goals`: synthesise UniDexFPM's functional goal grasps for the object library (issue 15)
//! and write them, with a per-category summary, to a folder. Each object's goals are cached in
//! `OUT/cache/` under a hash of what they depend on, so a killed run resumes where it stopped and
//! a second run with the same settings reads them back.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::{default_cache_dir, Category, LibraryConfig, ObjectLibrary, Split};
use unidex_sim::tasks::fpm::goals::summarize;
use unidex_sim::tasks::fpm::{GoalConfig, GoalSynthesis, ObjectGoals};
use unidex_sim::EnvConfig;

/// The goals config (TOML; every field optional).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalsFile {
    /// Seed of every candidate draw. Default 1.
    pub seed: u64,
    /// Seed of the object library (the training configs' `tasks.library_seed`). Default 0.
    pub library_seed: u64,
    /// Instances generated per category (the library's split depends on it). Default 140.
    pub instances_per_category: usize,
    /// Objects of each category and split given goals (the first ones of the library). Default 10.
    pub objects_per_category: usize,
    /// Categories (names of `Category`); empty: all 24.
    pub categories: Vec<String>,
    /// The synthesis settings.
    pub goals: GoalConfig,
}

impl Default for GoalsFile {
    fn default() -> Self {
        GoalsFile {
            seed: 1,
            library_seed: 0,
            instances_per_category: LibraryConfig::default().instances_per_category,
            objects_per_category: 10,
            categories: Vec::new(),
            goals: GoalConfig::default(),
        }
    }
}

fn split_name(s: Split) -> &'static str {
    match s {
        Split::Train => "train",
        Split::TestSeenCategory => "unseen objects",
        Split::TestUnseenCategory => "unseen categories",
    }
}

/// Runs the synthesis and writes `out/goals.json` and `out/goals.md`.
pub fn goals(config: Option<&Path>, out: &Path, objects_per_category: Option<usize>) -> Result<()> {
    let mut cfg: GoalsFile = match config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading goals config {}", p.display()))?;
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => GoalsFile::default(),
    };
    if let Some(n) = objects_per_category {
        cfg.objects_per_category = n;
    }
    let source = config.map_or("defaults".into(), |p| p.display().to_string());
    let cats: Vec<Category> = if cfg.categories.is_empty() {
        Category::ALL.to_vec()
    } else {
        cfg.categories
            .iter()
            .map(|c| {
                Category::from_name(c).with_context(|| {
                    format!("{source}: field `categories`: unknown category `{c}`")
                })
            })
            .collect::<Result<_>>()?
    };
    if cfg.objects_per_category == 0 {
        bail!("{source}: field `objects_per_category`: expected at least 1");
    }
    cfg.goals
        .validate()
        .with_context(|| format!("{source}: the [goals] section"))?;
    let env = EnvConfig::default();
    let urdf = asset_path(&env.hand_urdf);
    let urdf_text = std::fs::read_to_string(&urdf)
        .with_context(|| format!("reading hand URDF {}", urdf.display()))?;
    let model = HandModel::from_urdf_str(&urdf_text, &urdf)?;
    let lib = ObjectLibrary::generate(&LibraryConfig {
        seed: cfg.library_seed,
        instances_per_category: cfg.instances_per_category,
        ..Default::default()
    })?;
    // The first objects of every (category, split).
    let mut specs = Vec::new();
    for &c in &cats {
        for split in [
            Split::Train,
            Split::TestSeenCategory,
            Split::TestUnseenCategory,
        ] {
            specs.extend(
                lib.specs
                    .iter()
                    .filter(|s| s.category == Some(c) && s.split == split)
                    .take(cfg.objects_per_category),
            );
        }
    }
    let synth = GoalSynthesis {
        model: &model,
        model_fingerprint: Sha256::digest(urdf_text.as_bytes()).into(),
        physics: env.physics,
        config: cfg.goals.clone(),
        seed: cfg.seed,
    };
    let cache: PathBuf = out.join("cache");
    let geometry_cache = default_cache_dir();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let t0 = Instant::now();
    println!(
        "synthesising goals for {} objects ({} categories) into {}",
        specs.len(),
        cats.len(),
        out.display()
    );
    let all: Vec<ObjectGoals> = specs
        .par_iter()
        .map(|s| {
            synth
                .cached(s, Some(&geometry_cache), &cache)
                .with_context(|| format!("goals of {}", s.name))
        })
        .collect::<Result<_>>()?;
    let wall = t0.elapsed().as_secs_f64();
    let goals: Vec<_> = all.iter().flat_map(|o| o.goals.iter().cloned()).collect();
    write_atomic(&out.join("goals.json"), &serde_json::to_string(&goals)?)?;
    let md = report(&cfg, &all, wall);
    write_atomic(&out.join("goals.md"), &md)?;
    print!("{md}");
    Ok(())
}

/// Runs `unidex goal-clusters`: the goals of `config` clustered into `out`; prints `clusters.md`.
pub fn goal_clusters(config: &Path, out: &Path) -> Result<()> {
    use unidex_trainer::fpm::{write_goal_clusters, GoalClusterConfig};
    let cfg = GoalClusterConfig::from_toml_file(config)?;
    let env = EnvConfig::default();
    let urdf = asset_path(&env.hand_urdf);
    let urdf_text = std::fs::read_to_string(&urdf)
        .with_context(|| format!("reading hand URDF {}", urdf.display()))?;
    let model = HandModel::from_urdf_str(&urdf_text, &urdf)?;
    let t0 = Instant::now();
    write_goal_clusters(&cfg, &config.display().to_string(), &model, out)?;
    print!(
        "{}",
        std::fs::read_to_string(out.join("clusters.md"))
            .with_context(|| format!("reading {}", out.join("clusters.md").display()))?
    );
    println!(
        "\n{:.0} s; written to {}",
        t0.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

/// The summary table: goals per category and split, the parts they are on, and why candidates
/// were dropped.
fn report(cfg: &GoalsFile, all: &[ObjectGoals], wall: f64) -> String {
    let (total, rows) = summarize(all);
    let goals: usize = all.iter().map(|o| o.goals.len()).sum();
    let full = all
        .iter()
        .filter(|o| o.goals.len() >= cfg.goals.per_object)
        .count();
    let mut s = format!(
        "# Functional goals (UniDexFPM, issue 15)\n\n{goals} goals on {} objects of {} categories \
         ({full} objects with the full {} goals); seed {}, {:.0} s of synthesis (cached objects \
         are read back).\n\n| category | split | objects | goals | parts (goals) |\n|---|---|---:|---:|---|\n",
        all.len(),
        rows.iter()
            .map(|r| r.0.as_str())
            .collect::<std::collections::BTreeSet<_>>()
            .len(),
        cfg.goals.per_object,
        cfg.seed,
        wall
    );
    for (cat, split, objects, n) in &rows {
        let mut parts: std::collections::BTreeMap<&str, usize> = Default::default();
        for o in all
            .iter()
            .filter(|o| &o.category == cat && o.split == *split)
        {
            for g in &o.goals {
                *parts.entry(g.part.as_str()).or_default() += 1;
            }
        }
        let parts: Vec<String> = parts.iter().map(|(p, k)| format!("{p} {k}")).collect();
        s += &format!(
            "| {cat} | {} | {objects} | {n} | {} |\n",
            split_name(*split),
            parts.join(", ")
        );
    }
    let by_split = |sp: Split| -> usize {
        all.iter()
            .filter(|o| o.split == sp)
            .map(|o| o.goals.len())
            .sum()
    };
    s += &format!(
        "\nGoals per split: train {}, unseen objects {}, unseen categories {}.\n\nCandidates: {} \
         tried, {} kept ({:.1}%); dropped: no point on the part {}, open hand intersecting {}, \
         too few contacts {}, wrench check {}, slipped in the hold test {}.\n",
        by_split(Split::Train),
        by_split(Split::TestSeenCategory),
        by_split(Split::TestUnseenCategory),
        total.candidates,
        total.accepted,
        100.0 * total.accepted as f64 / total.candidates.max(1) as f64,
        total.no_point,
        total.start_collision,
        total.few_contacts,
        total.wrench,
        total.slipped
    );
    s
}
