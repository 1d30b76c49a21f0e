//! Replays snapshot selection (`train.select_every`, `trainer/src/train/selection.rs`) over the
//! checkpoints a run kept: for each one, the mean-action success on the validation episodes and
//! on the evaluation's training split (`tasks.eval_repeats` jittered starts), then the snapshot
//! selection would pick with the given schedule and its evaluation figure, beside the last
//! checkpoint's (checkpoints before `from` are skipped; with `end`, the run is read as if it
//! had stopped after `end` iterations: the checkpoints after it are ignored). Training is unchanged by selection, so a run trained without it but keeping every
//! checkpoint it validates (`train.keep_checkpoints`) shows what selection gives.
//!
//! `cargo run --release -p unidex-trainer --example selection_replay -- RUN_DIR [episodes 32]
//! [every 50] [from 0] [end]`

use unidex_sim::objects::Split;
use unidex_trainer::runner::{EnvRunner, MeanAction};
use unidex_trainer::tasks::{TaskSet, EVAL_SPLITS};
use unidex_trainer::train::{fresh_model, load_hand, with_threads, RunDir};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let root = std::path::PathBuf::from(
        args.get(1)
            .ok_or("usage: selection_replay RUN_DIR [episodes] [every] [from] [end]")?,
    );
    let arg = |i: usize, d: usize| -> Result<usize, std::num::ParseIntError> {
        args.get(i).map_or(Ok(d), |s| s.parse())
    };
    let (episodes, every, from, end) = (arg(2, 32)?, arg(3, 50)?, arg(4, 0)?, arg(5, usize::MAX)?);
    let run = RunDir::new(&root);
    let cfg = run.load_config()?;
    let model = load_hand(&cfg)?;
    let train = cfg.tasks.build(Split::Train, "run")?;
    let validation = cfg.tasks.validation_set(&train, episodes);
    let eval = cfg.tasks.eval_set(EVAL_SPLITS[0], &train, "run")?;
    let mut iterations = run.checkpoint_iterations()?;
    iterations.retain(|&i| i <= end);
    let rows = with_threads(
        cfg.threads,
        |par| -> Result<Vec<_>, Box<dyn std::error::Error + Send + Sync>> {
            let successes = |ac: &mut unidex_trainer::ppo::ActorCritic, set: &TaskSet| {
                let n = cfg.ppo.num_envs.min(set.tasks.len());
                let mut runner = EnvRunner::new(n, &cfg.env, model.clone());
                runner
                    .evaluate_tasks(&mut MeanAction { ac, par }, set)
                    .map(|(st, _)| st.successes)
            };
            let mut rows = Vec::new();
            let last = iterations.last().copied();
            for &i in iterations.iter().filter(|&&i| i >= from || Some(i) == last) {
                let (mut ac, _) = fresh_model(&cfg);
                RunDir::load_from(&run.checkpoint_path(i), &mut ac, None)?;
                let v = successes(&mut ac, &validation)?;
                let e = successes(&mut ac, &eval)?;
                println!(
                    "iteration {i:6}: validation {v:3}/{episodes}  eval {e:3}/{}",
                    eval.tasks.len()
                );
                rows.push((i, v, e));
            }
            Ok(rows)
        },
    )?
    .map_err(|e| e.to_string())?;
    let last = *rows.last().ok_or("the run holds no checkpoint")?;
    let picked = rows
        .iter()
        .filter(|r| r.0 == last.0 || (r.0 >= from && r.0 % every == 0))
        .max_by_key(|r| (r.1, r.0))
        .expect("the last checkpoint is a candidate");
    let oracle = rows.iter().max_by_key(|r| (r.2, r.0)).expect("rows");
    let n = eval.tasks.len();
    println!(
        "selected (every {every} from {from}): iteration {} validation {}/{episodes} eval {}/{n}",
        picked.0, picked.1, picked.2
    );
    println!("last checkpoint: iteration {} eval {}/{n}", last.0, last.2);
    println!(
        "best eval of any kept checkpoint: iteration {} eval {}/{n}",
        oracle.0, oracle.2
    );
    Ok(())
}
