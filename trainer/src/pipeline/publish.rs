//! The end of a pipeline run: the chosen generalist (the last one, unless the last GiGSL cycle made
//! it worse) becomes the run's policy in
//! `RUN_DIR/checkpoints/` (where `unidex eval`, `export` and `rollout` look), and `RUN_DIR/eval.md`
//! shows every generalist on the three splits in the layout of Table 1 (the vision generalists
//! after the state ones, and in `RUN_DIR/vision.json`).

use serde::{Deserialize, Serialize};

use super::driver::Driver;
use super::gigsl::Walked;
use super::StageResult;
use crate::tasks::{split_name, EVAL_SPLITS};
use crate::train::run_dir::write_atomic;
use crate::train::{fresh_model, RunDir, SplitResult};
use crate::Result;

/// One generalist's evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneralistEval {
    /// `SG_1`, `SG_2`, …
    pub name: String,
    /// The stage that made it (the last curriculum level, or a distillation).
    pub stage: String,
    /// Success on the train / unseen-object / unseen-category splits.
    pub splits: Vec<SplitResult>,
}

/// The generalists' success in the layout of Table 1: one row per generalist, one column per
/// split (train; unseen objects of seen categories; unseen categories); row `chosen` is the run's
/// policy.
pub fn table1_markdown(rows: &[GeneralistEval], chosen: usize) -> String {
    let mut s = String::from("| policy | made by |");
    for split in EVAL_SPLITS {
        s.push_str(&format!(" {} |", split_name(split)));
    }
    s.push_str("\n|---|---|---:|---:|---:|\n");
    for (k, g) in rows.iter().enumerate() {
        let name = if k == chosen {
            format!("**{} (final)**", g.name)
        } else {
            g.name.clone()
        };
        s.push_str(&format!("| {name} | {} |", g.stage));
        for split in EVAL_SPLITS {
            match g.splits.iter().find(|r| r.split == split_name(split)) {
                Some(r) => s.push_str(&format!(
                    " {:.1}% ({}/{}) |",
                    100.0 * r.success_rate,
                    r.successes,
                    r.episodes
                )),
                None => s.push_str(" - |"),
            }
        }
        s.push('\n');
    }
    s
}

/// Writes the chosen generalist to `RUN_DIR/checkpoints/iter-N/` (N: the iterations of every PPO and
/// DAgger stage together), `eval.md`, `eval.json` and `gigsl.json`, and marks the manifest finished.
/// Returns `eval.md`.
pub(crate) fn publish(d: &Driver, walked: &Walked) -> Result<String> {
    let (mut iterations, mut env_steps, mut wall_s) = (0usize, 0u64, 0.0f64);
    for s in &d.manifest().stages {
        wall_s += s.wall_s;
        match &s.result {
            StageResult::Ppo(r) => {
                (iterations, env_steps) = (iterations + r.iterations, env_steps + r.env_steps)
            }
            StageResult::Distill(r) => {
                (iterations, env_steps) = (iterations + r.iterations, env_steps + r.env_steps)
            }
            _ => {}
        }
    }
    let (mut ac, mut adam) = fresh_model(&d.cfg);
    let mut state = RunDir::load_from(&walked.policy, &mut ac, Some(&mut adam))?;
    (state.iteration, state.env_steps, state.wall_s) = (iterations, env_steps, wall_s);
    let run = RunDir::new(&d.root);
    run.save(&ac, &adam, &state, &d.cfg, 1)?;
    let last = &walked.generalists[walked.chosen];
    let rows: Vec<GeneralistEval> = walked
        .generalists
        .iter()
        .chain(&walked.vision)
        .cloned()
        .collect();
    let mut md = format!(
        "# Success rates of the generalists (layout of Table 1)\n\n{}\nGiGSL: {}. The final policy is {} (`{}`), copied to `checkpoints/iter-{iterations:06}/`.\n",
        table1_markdown(&rows, walked.chosen),
        walked.stop_reason,
        last.name,
        walked
            .policy
            .strip_prefix(&d.root)
            .unwrap_or(&walked.policy)
            .display(),
    );
    if !walked.vision.is_empty() {
        md.push_str(&format!(
            "The vision generalists (VG_i, on R_t and the point cloud only) are distilled from {}; \
             each is the `student.safetensors` of the stage that made it.\n",
            last.name
        ));
        let json = serde_json::to_vec_pretty(&walked.vision).expect("serialises");
        write_atomic(&d.root.join("vision.json"), &json)?;
    }
    write_atomic(&d.root.join("eval.md"), md.as_bytes())?;
    let json = serde_json::to_vec_pretty(&last.splits).expect("eval serialises");
    write_atomic(&d.root.join("eval.json"), &json)?;
    let json = serde_json::to_vec_pretty(&walked.generalists).expect("serialises");
    write_atomic(&d.root.join("gigsl.json"), &json)?;
    d.finish()?;
    Ok(md)
}
