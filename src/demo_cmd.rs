//! `unidex demo`: a shipped policy through the runtime on a few tasks of each evaluation split of
//! the run that made it (train / unseen objects / unseen categories), a success table, and the
//! first episode of each split recorded to MCAP, and the table as `OUT/demo.json` (which
//! `unidex report` shows when OUT is `RUN/demo`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::Split;
use unidex_sim::rollout::run_episode_with_points;
use unidex_sim::GraspEnv;
use unidex_trainer::report::{DemoSplit, DemoSummary, DEMO_SUMMARY};
use unidex_trainer::tasks::{split_name, EVAL_SPLITS};
use unidex_trainer::train::run_dir::write_atomic;

use crate::export_cmd::run_config_path;
use crate::policy_load::LoadedPolicy;

/// The policy `unidex demo` runs by default (under `assets/`).
pub const DEFAULT_POLICY: &str = "policies/ppo-box/policy.udx";

/// The default policy's path.
pub fn default_policy() -> PathBuf {
    asset_path(Path::new(DEFAULT_POLICY))
}

fn short(split: Split) -> &'static str {
    match split {
        Split::Train => "train",
        Split::TestSeenCategory => "unseen-objects",
        Split::TestUnseenCategory => "unseen-categories",
    }
}

/// Runs `episodes` tasks of each split (spread evenly over the split's evaluation tasks, with their
/// start jitter), records the first of each into `out/demo-<split>.mcap` and writes the table to
/// `out/demo.json`.
pub fn demo(policy: &Path, episodes: usize, out: &Path) -> Result<()> {
    let name = policy.display().to_string();
    let mut loaded = LoadedPolicy::load(&name, None)?;
    let shown = policy
        .canonicalize()
        .unwrap_or_else(|_| policy.to_path_buf());
    let rc = run_config_path(policy);
    let run = loaded.run.clone().with_context(|| {
        format!(
            "--policy {name}: the demo evaluates on the splits of the run that made the policy, \
             read from {} (written by `unidex export`)",
            rc.display()
        )
    })?;
    let urdf = asset_path(&loaded.env.hand_urdf);
    let urdf_text = std::fs::read_to_string(&urdf)
        .with_context(|| format!("reading hand URDF {}", urdf.display()))?;
    let model = Arc::new(HandModel::from_urdf_str(&urdf_text, &urdf)?);
    let source = rc.display().to_string();
    let train = run.tasks.build(Split::Train, &source)?;
    let mut env = GraspEnv::new(loaded.env.clone(), model.clone());
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    println!(
        "{}: {episodes} episodes per split through the runtime (success at the last step)",
        shown.display()
    );
    let mut rows = Vec::new();
    for split in EVAL_SPLITS {
        let set = run.tasks.eval_set(split, &train, &source)?;
        let n = episodes.min(set.tasks.len());
        let mut ok = 0;
        let record = out.join(format!("demo-{}.mcap", short(split)));
        for k in 0..n {
            let task = set.tasks[k * set.tasks.len() / n];
            let object = &set.objects[task.object];
            loaded.set_task(object, task, model.clone())?;
            let path = (k == 0).then_some(record.as_path());
            let r = run_episode_with_points(
                &mut env,
                task,
                object,
                &mut loaded.policy,
                0,
                path.map(|p| (p, urdf_text.as_str())),
                None,
            )?;
            ok += r.success as usize;
        }
        rows.push((split, n, ok, record));
    }
    println!("| split | episodes | success | first episode |");
    println!("|---|---:|---:|---|");
    let mut summary = DemoSummary {
        policy: name.clone(),
        splits: Vec::new(),
    };
    for (split, n, ok, record) in rows {
        println!(
            "| {} | {n} | {ok} ({:.0}%) | {} |",
            split_name(split),
            100.0 * ok as f64 / n.max(1) as f64,
            record.display()
        );
        summary.splits.push(DemoSplit {
            split: split_name(split).to_string(),
            episodes: n,
            successes: ok,
            record: record
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
        });
    }
    let json = serde_json::to_vec_pretty(&summary).expect("JSON");
    write_atomic(&out.join(DEMO_SUMMARY), &json)?;
    Ok(())
}
