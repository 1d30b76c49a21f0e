//! Snapshot selection (`train.select_every`): validation never changes the training, the run's
//! policy is the best validated snapshot (the later one on ties), its validation starts are not
//! the evaluation's, and a killed run resumes to the same choice.

use std::path::Path;

mod common;

use unidex_trainer::ppo::ActorCritic;
use unidex_trainer::tasks::EVAL_SPLITS;
use unidex_trainer::train::selection::{self, load_best, Selection, Validation, BEST_DIR};
use unidex_trainer::train::{fresh_model, train_ppo, Quiet, RunDir, TrainConfig};

fn tiny() -> TrainConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let mut cfg = TrainConfig::from_toml_file(&path).unwrap();
    cfg.train.evaluate = false;
    cfg
}

fn selecting() -> TrainConfig {
    let mut cfg = tiny();
    cfg.train.select_every = 2;
    cfg.train.select_from = 4;
    cfg.train.select_episodes = 3;
    cfg.tasks.eval_start_jitter = [0.01, 3.0];
    cfg
}

fn params_hash(ac: &ActorCritic) -> String {
    common::policy_hash(ac)
}

/// The weights of the run's newest checkpoint (whatever its policy is).
fn last_checkpoint_hash(run: &Path) -> String {
    let dir = RunDir::new(run);
    let cfg = dir.load_config().unwrap();
    let (mut ac, _) = fresh_model(&cfg);
    RunDir::load_from(&dir.latest().unwrap().unwrap(), &mut ac, None).unwrap();
    params_hash(&ac)
}

/// The metrics lines without timing fields and, with `strip_validation`, without the validation.
fn metrics(run: &Path, strip_validation: bool) -> Vec<String> {
    let drop: &[&str] = if strip_validation {
        &["validation_success"]
    } else {
        &[]
    };
    common::metrics_without(run, drop)
}

#[test]
fn selection_trains_the_same_weights_and_reports_the_best_validated_snapshot() {
    let dir = tempfile::tempdir().unwrap();
    let (plain, sel) = (dir.path().join("plain"), dir.path().join("sel"));
    let mut cfg = selecting();
    cfg.train.evaluate = true;
    let mut plain_cfg = cfg.clone();
    plain_cfg.train.select_every = 0;
    train_ppo(&plain_cfg, &plain, false, None, &mut Quiet).unwrap();
    let s = train_ppo(&cfg, &sel, false, None, &mut Quiet).unwrap();
    // Validation reads the policy only: the training is bit-identical.
    assert_eq!(last_checkpoint_hash(&plain), last_checkpoint_hash(&sel));
    assert_eq!(metrics(&plain, true), metrics(&sel, true));
    assert!(!plain.join(BEST_DIR).exists());
    // Validations at iterations 4, 6 and 8 (select_from 4, every 2; the last one always).
    let lines = RunDir::new(&sel).read_metrics().unwrap();
    let validated: Vec<(usize, f64)> = lines
        .iter()
        .filter_map(|m| {
            Some((
                m["iteration"].as_u64()? as usize,
                m["validation_success"].as_f64()?,
            ))
        })
        .collect();
    assert_eq!(
        validated.iter().map(|v| v.0).collect::<Vec<_>>(),
        vec![4, 6, 8]
    );
    assert_eq!(s.validation_env_steps, 3 * 3 * 16);
    assert_eq!(selection::validation_env_steps(&cfg, 5), 3 * 16);
    // The choice: most successes, the later iteration on ties.
    let want = validated
        .iter()
        .copied()
        .max_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
        .unwrap()
        .0;
    let (v, best_dir) = load_best(&RunDir::new(&sel)).unwrap().unwrap();
    assert_eq!(v.iteration, want);
    assert_eq!(s.selected, Some(v));
    assert_eq!(v.episodes, 3);
    assert_eq!(
        std::fs::read_dir(sel.join(BEST_DIR)).unwrap().count(),
        1,
        "one snapshot kept"
    );
    // The run's policy, for eval / export / the students, is that snapshot.
    let (_, ac, state) = RunDir::new(&sel).load_policy().unwrap();
    assert_eq!(state.iteration, want);
    let (mut direct, _) = fresh_model(&cfg);
    RunDir::load_from(&best_dir, &mut direct, None).unwrap();
    assert_eq!(params_hash(&ac), params_hash(&direct));
    let md = std::fs::read_to_string(sel.join("eval.md")).unwrap();
    assert!(
        md.contains(&format!("policy: the snapshot of iteration {want}")),
        "{md}"
    );
    let plain_md = std::fs::read_to_string(plain.join("eval.md")).unwrap();
    assert!(!plain_md.contains("policy: the snapshot"));
}

#[test]
fn a_killed_selecting_run_resumes_to_the_same_choice() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = selecting();
    let full = dir.path().join("full");
    train_ppo(&cfg, &full, false, None, &mut Quiet).unwrap();
    let best_of = |run: &Path| {
        let (v, d) = load_best(&RunDir::new(run)).unwrap().unwrap();
        let (mut ac, _) = fresh_model(&cfg);
        RunDir::load_from(&d, &mut ac, None).unwrap();
        (v, params_hash(&ac))
    };
    // Stopped after 6 iterations: checkpoint 4, validations 4 and 6 done.
    let part = dir.path().join("part");
    train_ppo(&cfg, &part, false, Some(6), &mut Quiet).unwrap();
    train_ppo(&cfg, &part, true, None, &mut Quiet).unwrap();
    assert_eq!(best_of(&full), best_of(&part));
    assert_eq!(metrics(&full, false), metrics(&part, false));
    // Killed after a snapshot was kept but before the checkpoint after it: the best on disk is
    // from a later iteration than the checkpoint the run resumes from, and re-validating the
    // iterations in between ends with the same choice.
    let late = dir.path().join("late");
    train_ppo(&cfg, &late, false, Some(6), &mut Quiet).unwrap();
    std::fs::remove_dir_all(late.join(BEST_DIR)).unwrap();
    copy_dir(&full.join(BEST_DIR), &late.join(BEST_DIR));
    train_ppo(&cfg, &late, true, None, &mut Quiet).unwrap();
    assert_eq!(best_of(&full), best_of(&late));
    // A fresh run in a folder left with a best snapshot (but no checkpoint) starts without it.
    let stale = dir.path().join("stale");
    std::fs::create_dir_all(&stale).unwrap();
    copy_dir(&full.join(BEST_DIR), &stale.join(BEST_DIR));
    let mut short = cfg.clone();
    short.train.iterations = 4;
    train_ppo(&short, &stale, false, None, &mut Quiet).unwrap();
    assert_eq!(
        load_best(&RunDir::new(&stale))
            .unwrap()
            .unwrap()
            .0
            .iteration,
        4
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

#[test]
fn a_snapshot_is_kept_only_when_it_beats_the_best() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = selecting();
    let run_path = dir.path().join("run");
    let mut short = cfg.clone();
    short.train.select_every = 0;
    train_ppo(&short, &run_path, false, None, &mut Quiet).unwrap();
    let run = RunDir::new(&run_path);
    let (_, ac, mut state) = run.load_policy().unwrap();
    let train = cfg
        .tasks
        .build(unidex_sim::objects::Split::Train, "tiny")
        .unwrap();
    let mut sel = Selection::open(&run, &cfg, &train, false).unwrap().unwrap();
    let mut offer = |iteration: usize, successes: usize| {
        state.iteration = iteration;
        let v = Validation {
            iteration,
            env_steps: 0,
            episodes: 3,
            successes,
            sticky_successes: successes,
        };
        sel.offer(&run, &cfg, &ac, None, &state, v).unwrap()
    };
    assert!(offer(4, 2));
    assert!(!offer(6, 1), "fewer successes");
    assert!(offer(8, 2), "as many, later");
    assert!(!offer(8, 2), "the same one again");
    let (v, d) = load_best(&run).unwrap().unwrap();
    assert_eq!((v.iteration, v.successes), (8, 2));
    assert!(d.ends_with("best/iter-000008"));
    assert_eq!(
        std::fs::read_dir(run_path.join(BEST_DIR)).unwrap().count(),
        1
    );
    // A damaged validation record is an error naming the file.
    std::fs::write(d.join(selection::VALIDATION_FILE), b"{\"iteration\": 1}").unwrap();
    let e = load_best(&run).unwrap_err().to_string();
    assert!(
        e.contains("validation.json") && e.contains("successes"),
        "{e}"
    );
}

#[test]
fn validation_starts_are_seeded_apart_from_the_evaluation_starts() {
    let cfg = selecting();
    let train = cfg
        .tasks
        .build(unidex_sim::objects::Split::Train, "tiny")
        .unwrap();
    let a = cfg.tasks.validation_set(&train, 7);
    let b = cfg.tasks.validation_set(&train, 7);
    assert_eq!(a.tasks, b.tasks, "deterministic");
    assert_eq!(a.tasks.len(), 7);
    let eval = cfg.tasks.eval_set(EVAL_SPLITS[0], &train, "tiny").unwrap();
    // The training-evaluation tasks (fresh rotations of the training objects here) in turn, each
    // start jittered within the evaluation's bounds.
    let base = cfg.tasks.train_eval(&train).tasks;
    let n = base.len();
    for (i, t) in a.tasks.iter().enumerate() {
        assert_eq!(
            (t.object, t.rotation),
            (base[i % n].object, base[i % n].rotation)
        );
        let shift = t.start_offset[..3]
            .iter()
            .map(|v| v * v)
            .sum::<f32>()
            .sqrt();
        let angle = t.start_offset[3..]
            .iter()
            .map(|v| v * v)
            .sum::<f32>()
            .sqrt();
        assert!(shift > 0.0 && shift <= 0.01 + 1e-6, "{shift}");
        assert!(angle <= 3f32.to_radians() + 1e-6, "{angle}");
        assert!(
            eval.tasks.iter().all(|e| e.start_offset != t.start_offset),
            "validation start {i} is an evaluation start"
        );
    }
}

#[test]
fn selection_settings_are_checked() {
    let bad = |extra: &str| {
        TrainConfig::from_toml_str(&format!("[train]\nselect_every = 50\n{extra}"), "sel.toml")
            .unwrap_err()
            .to_string()
    };
    let e = bad("select_episodes = 0\n");
    assert!(
        e.contains("sel.toml") && e.contains("train.select_episodes"),
        "{e}"
    );
    let e = bad("iterations = 100\nselect_from = 200\n");
    assert!(e.contains("train.select_from"), "{e}");
    let cfg = TrainConfig::from_toml_str("[train]\nselect_every = 50\n", "sel.toml").unwrap();
    assert_eq!((cfg.train.select_episodes, cfg.train.select_from), (32, 0));
}

#[test]
fn the_committed_one_task_recipe_stays_within_two_million_env_steps_with_its_validations() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/ppo-one-task.toml");
    let cfg = TrainConfig::from_toml_file(&path).unwrap();
    assert!(
        cfg.train.select_every > 0,
        "the recipe selects its snapshot"
    );
    let l = &cfg.train;
    let training = (l.iterations * cfg.ppo.num_envs * cfg.ppo.rollout_steps) as u64;
    let validation = selection::validation_env_steps(&cfg, l.iterations);
    // Issue 13's budget (≤ 2 M env steps) counts the validation episodes too.
    assert_eq!((training, validation), (1_843_200, 147_200));
    assert!(training + validation <= 2_000_000);
}
