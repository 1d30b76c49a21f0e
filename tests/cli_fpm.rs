//! `unidex goals` and `unidex fpm` end to end on the smoke configs (issue 15): goals synthesised,
//! summarised and cached (a second run reads the cache and writes the same bytes), then a PPO
//! expert trained on them and evaluated, twice with the same bits.

use std::path::{Path, PathBuf};

mod common;
use common::{kill_when_exists, run_ok, unidex};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/configs")
        .join(name)
}

/// The smoke config `name` pointed at the goals file `goals` instead of its default path, with
/// `extra` lines after the `goals` line.
fn config_with_goals(name: &str, goals: &Path, extra: &str) -> String {
    std::fs::read_to_string(config(name)).unwrap().replace(
        "goals = \"runs/tiny-goals/goals.json\"",
        &format!("goals = {:?}{extra}", goals.display().to_string()),
    )
}

/// `unidex fpm --config cfg --out out`.
fn fpm(
    cfg: impl AsRef<std::ffi::OsStr>,
    out: impl AsRef<std::ffi::OsStr>,
) -> std::process::Command {
    let mut c = unidex();
    c.args(["fpm", "--config"]).arg(cfg).arg("--out").arg(out);
    c
}

/// An `eval.json` without its wall time (the part two runs of one config share).
fn eval_without_wall_time(p: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("wall_s");
    v
}

/// Two expert runs `a` and `b` that ended at iteration `last` with the same metrics, evaluation
/// (but its wall time) and final weights.
fn assert_same_run(a: &Path, b: &Path, last: usize) {
    assert_eq!(
        std::fs::read_to_string(a.join("metrics.jsonl")).unwrap(),
        std::fs::read_to_string(b.join("metrics.jsonl")).unwrap()
    );
    assert_eq!(
        eval_without_wall_time(&a.join("eval.json")),
        eval_without_wall_time(&b.join("eval.json"))
    );
    let weights = |r: &Path| {
        std::fs::read(r.join(format!("checkpoints/iter-{last:06}/model.safetensors"))).unwrap()
    };
    assert_eq!(weights(a), weights(b));
}

/// Synthesises the smoke goals (`tiny-fpm-goals.toml`) into `dir/goals`; returns that folder.
fn smoke_goals(dir: &Path) -> PathBuf {
    let goals = dir.join("goals");
    run_ok(
        unidex()
            .args(["goals", "--config"])
            .arg(config("tiny-fpm-goals.toml"))
            .arg("--out")
            .arg(&goals),
    );
    goals
}

#[test]
fn goals_then_an_expert_run_end_to_end_and_repeat_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let goals = dir.path().join("goals");
    let out = run_ok(
        unidex()
            .args(["goals", "--config"])
            .arg(config("tiny-fpm-goals.toml"))
            .arg("--out")
            .arg(&goals),
    );
    assert!(out.contains("| box | train | 1 | 2 |"), "{out}");
    let json = std::fs::read(goals.join("goals.json")).unwrap();
    let parsed: Vec<serde_json::Value> = serde_json::from_slice(&json).unwrap();
    assert_eq!(
        parsed.len(),
        8,
        "two goals on each object: a training and an unseen box and mug"
    );
    assert!(goals.join("goals.md").exists());
    // A second run reads every object from the cache and writes the same goals.
    run_ok(
        unidex()
            .args(["goals", "--config"])
            .arg(config("tiny-fpm-goals.toml"))
            .arg("--out")
            .arg(&goals),
    );
    assert_eq!(std::fs::read(goals.join("goals.json")).unwrap(), json);

    let text = config_with_goals("tiny-fpm.toml", &goals.join("goals.json"), "");
    let cfg = dir.path().join("tiny-fpm.toml");
    std::fs::write(&cfg, text).unwrap();
    let run = |name: &str| {
        let r = dir.path().join(name);
        run_ok(&mut fpm(&cfg, &r));
        r
    };
    let (a, b) = (run("a"), run("b"));
    let lines = std::fs::read_to_string(a.join("metrics.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 3);
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("eval.json")).unwrap()).unwrap();
    assert_eq!(
        eval["episodes"], 4,
        "one episode of each of the 4 training goals"
    );
    assert_same_run(&a, &b, 3);

    // The finished expert's rollout, recorded with its goal, replays bit-exactly.
    let log = dir.path().join("fpm.mcap");
    let printed = run_ok(
        unidex()
            .args(["rollout", "--episodes", "2", "--policy"])
            .arg(&a)
            .arg("--record")
            .arg(&log),
    );
    assert!(
        printed.contains("success ") && printed.contains("candidate"),
        "{printed}"
    );
    for k in 0..2 {
        let file = dir.path().join(format!("fpm-{k:03}.mcap"));
        let replayed = run_ok(unidex().arg("replay").arg(&file));
        assert!(replayed.contains("replayed bit-exactly"), "{replayed}");
    }

    // Killed with SIGKILL after a checkpoint and resumed: the same metrics, evaluation and weights
    // as a run never stopped.
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "iterations = 3\n",
        "iterations = 12\ncheckpoint_every = 2\n",
    );
    let cfg = dir.path().join("tiny-fpm-ckpt.toml");
    std::fs::write(&cfg, text).unwrap();
    let full = dir.path().join("full");
    run_ok(&mut fpm(&cfg, &full));
    let killed = dir.path().join("killed");
    let child = fpm(&cfg, &killed)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    kill_when_exists(
        child,
        &killed.join("checkpoints/iter-000002"),
        "the run never wrote its first checkpoint",
    );
    assert!(
        !killed.join("eval.json").exists(),
        "the run ended before it was killed: resume not exercised"
    );
    let out = run_ok(fpm(&cfg, &killed).arg("--resume"));
    assert!(out.contains("resuming at iteration"), "{out}");
    assert_same_run(&full, &killed, 12);
    // The finished run extended by a larger `iterations` ends as a run made with it from the
    // start: the same metrics, evaluation and weights.
    let longer = dir.path().join("longer.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&longer, text.replace("iterations = 12", "iterations = 14")).unwrap();
    let long = dir.path().join("long");
    run_ok(&mut fpm(&longer, &long));
    let out = run_ok(fpm(&longer, &killed).arg("--resume"));
    assert!(
        out.contains("extending the run from 12 to 14 iterations")
            && out.contains("resuming at iteration 13"),
        "{out}"
    );
    assert_same_run(&long, &killed, 14);
    assert_eq!(
        std::fs::read_to_string(long.join("config.toml")).unwrap(),
        std::fs::read_to_string(killed.join("config.toml")).unwrap()
    );
    // Shortening it is refused by name; so is any other change.
    let out = fpm(&cfg, &killed).arg("--resume").output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("iterations") && err.contains("newest checkpoint (iteration 14"),
        "{err}"
    );
    let other = dir.path().join("other.toml");
    std::fs::write(
        &other,
        std::fs::read_to_string(&longer)
            .unwrap()
            .replace("checkpoint_every = 2", "checkpoint_every = 3"),
    )
    .unwrap();
    let out = fpm(&other, &killed).arg("--resume").output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("another config"));
}

/// Goal clustering (issue 15) on the smoke goals: every goal gets a cluster (the training goals
/// fill every cluster), a second run writes the same files, and an expert trained on one cluster
/// sees only that cluster's training goals; a cluster beyond the assignment is refused by name.
#[test]
fn goal_clusters_then_an_expert_on_one_cluster() {
    let dir = tempfile::tempdir().unwrap();
    let goals = smoke_goals(dir.path());
    let goals_json = goals.join("goals.json");
    let text = config_with_goals("tiny-goal-clusters.toml", &goals_json, "");
    let cfg = dir.path().join("clusters.toml");
    std::fs::write(&cfg, text).unwrap();
    let cluster = |name: &str| {
        let out = dir.path().join(name);
        let printed = run_ok(
            unidex()
                .args(["goal-clusters", "--config"])
                .arg(&cfg)
                .arg("--out")
                .arg(&out),
        );
        assert!(
            printed.contains("| cluster | training goals |"),
            "{printed}"
        );
        out
    };
    let (a, b) = (cluster("a"), cluster("b"));
    for f in [
        "assignment.json",
        "clusters.json",
        "clusters.md",
        "encoder.safetensors",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs between two runs"
        );
    }
    let assignment: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("assignment.json")).unwrap()).unwrap();
    let clusters: Vec<u64> = assignment["cluster"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap())
        .collect();
    let all: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(goals.join("goals.json")).unwrap()).unwrap();
    assert_eq!(clusters.len(), all.len());
    let train_in = |k: u64| {
        all.iter()
            .zip(&clusters)
            .filter(|(g, &c)| g["split"] == "train" && c == k)
            .count()
    };
    assert!(train_in(0) > 0 && train_in(1) > 0, "{clusters:?}");

    // An expert on cluster 0 evaluates exactly that cluster's training goals.
    let expert = config_with_goals(
        "tiny-fpm.toml",
        &goals_json,
        &format!(
            "\nclusters = {:?}\ncluster = 0",
            a.join("assignment.json").display().to_string()
        ),
    );
    let ecfg = dir.path().join("expert.toml");
    std::fs::write(&ecfg, &expert).unwrap();
    let run = dir.path().join("expert");
    run_ok(&mut fpm(&ecfg, &run));
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval["episodes"], train_in(0) as u64, "{eval}");
    assert_eq!(
        eval["per_goal"].as_array().unwrap().len(),
        train_in(0),
        "{eval}"
    );
    assert_eq!(eval["per_cluster"][0]["cluster"], 0, "{eval}");
    assert_eq!(
        eval["per_cluster"][0]["episodes"],
        train_in(0) as u64,
        "{eval}"
    );

    // One expert on the union of two clusters (the paper's SE on a subset) reports each.
    std::fs::write(&ecfg, expert.replace("cluster = 0", "cluster = [1, 0]")).unwrap();
    let union = dir.path().join("union");
    run_ok(&mut fpm(&ecfg, &union));
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(union.join("eval.json")).unwrap()).unwrap();
    assert_eq!(
        eval["episodes"],
        (train_in(0) + train_in(1)) as u64,
        "{eval}"
    );
    let per: Vec<(u64, u64)> = eval["per_cluster"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["cluster"].as_u64().unwrap(),
                c["episodes"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        per,
        [(0, train_in(0) as u64), (1, train_in(1) as u64)],
        "{eval}"
    );

    for (bad, expected) in [
        ("cluster = 5", "cluster 5"),
        ("cluster = []", "at least one"),
    ] {
        std::fs::write(&ecfg, expert.replace("cluster = 0", bad)).unwrap();
        let out = fpm(&ecfg, dir.path().join("bad")).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(expected),
            "{bad}: {err}"
        );
    }

    // The mixture of the experts of clusters 0 and 1 against the single expert on both: on the
    // training goals each cluster's figures are its expert's and the single expert's own final
    // evaluations (the same goals and placement seeds), and a test split is evaluated too.
    std::fs::write(&ecfg, expert.replace("cluster = 0", "cluster = 1")).unwrap();
    let run1 = dir.path().join("expert1");
    run_ok(&mut fpm(&ecfg, &run1));
    let moe_cfg = dir.path().join("moe.toml");
    let moe = |text: String| {
        std::fs::write(&moe_cfg, text).unwrap();
        let mut c = unidex();
        c.args(["fpm-moe", "--config"])
            .arg(&moe_cfg)
            .arg("--out")
            .arg(dir.path().join("moe"));
        c
    };
    let experts = format!(
        "eval_episodes = 1\nsplits = [\"train\", \"test_seen_category\"]\nsingle = {:?}\n[experts]\n0 = {:?}\n1 = {:?}\n",
        union.display().to_string(),
        run.display().to_string(),
        run1.display().to_string()
    );
    let printed = run_ok(&mut moe(experts.clone()));
    assert!(printed.contains("| cluster | goals | mixture"), "{printed}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("moe/moe.json")).unwrap()).unwrap();
    let train = &m["splits"][0];
    assert_eq!(train["split"], "train", "{m}");
    let own = |r: &Path, k: u64| -> serde_json::Value {
        let e: serde_json::Value =
            serde_json::from_slice(&std::fs::read(r.join("eval.json")).unwrap()).unwrap();
        e["per_cluster"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["cluster"] == k)
            .unwrap()["successes"]
            .clone()
    };
    for (i, (k, r)) in [(0u64, &run), (1, &run1)].into_iter().enumerate() {
        let row = &train["clusters"][i];
        assert_eq!(row["cluster"], k, "{m}");
        assert_eq!(row["episodes"], train_in(k) as u64, "{m}");
        assert_eq!(row["moe_successes"], own(r, k), "{m}");
        assert_eq!(row["single_successes"], own(&union, k), "{m}");
    }
    assert_eq!(m["splits"][1]["split"], "test_seen_category", "{m}");

    // An expert filed under another cluster than it was trained on is refused by name.
    let out = moe(experts.replace("\n1 = ", "\n2 = ")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("cluster 2") && err.contains("expert1"),
        "{err}"
    );
}

/// `goal_indices` picks goals of the filtered list in order (an index past its end is refused by
/// name), and the periodic mean-action validation logs its figures without changing a bit of the
/// training: the metrics with the validation keys removed equal a run without it.
#[test]
fn chosen_goals_and_a_validation_that_leaves_training_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let goals = smoke_goals(dir.path());
    let goals_json = goals.join("goals.json");
    let run = |name: &str, extra: &str| {
        let cfg = dir.path().join(format!("{name}.toml"));
        std::fs::write(&cfg, config_with_goals("tiny-fpm.toml", &goals_json, extra)).unwrap();
        let r = dir.path().join(name);
        let out = fpm(&cfg, &r).output().unwrap();
        (r, out)
    };
    let (plain, out) = run("plain", "\ngoal_indices = [2, 0]");
    assert!(out.status.success(), "{out:?}");
    // The at-rest clearance filter: a bound below every goal keeps them all, one above every
    // goal is refused by name.
    let (all, out) = run("all-clear", "\nmin_clearance = -1.0");
    assert!(out.status.success(), "{out:?}");
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(all.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval["goals"], 4, "{eval}");
    let (_, out) = run("none-clear", "\nmin_clearance = 1.0");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("min_clearance"),
        "{err}"
    );
    let (checked, out) = run(
        "checked",
        "\ngoal_indices = [2, 0]\nvalidate_every = 1\neval_object_region = [0.01, 0.01]",
    );
    assert!(out.status.success(), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("validation (mean action)"));
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(plain.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval["goals"], 2, "the two chosen goals");
    let lines = |p: &Path, strip: bool| -> Vec<serde_json::Value> {
        std::fs::read_to_string(p.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                if strip {
                    let o = v.as_object_mut().unwrap();
                    assert!(o.remove("validation_success").unwrap().as_f64().unwrap() <= 1.0);
                    assert!(o.remove("validation_min_factor").is_some());
                }
                v
            })
            .collect()
    };
    assert_eq!(lines(&plain, false), lines(&checked, true));
    // The evaluation's placement region is checked like the env's.
    let (_, out) = run("region", "\neval_object_region = [0.7, 0.0]");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("eval_object_region"), "{err}");
    let (_, out) = run("past", "\ngoal_indices = [0, 9]");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("goal_indices") && err.contains("index 9"),
        "{err}"
    );
}

/// The tolerance curriculum: with tolerances so wide that every step succeeds, each iteration
/// (window 1) tightens them by `factor`, the metrics log the multiplier in use, and a run
/// resumed from a checkpoint in the middle ends with the same metrics and evaluation.
#[test]
fn the_tolerance_curriculum_tightens_and_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let goals = smoke_goals(dir.path());
    let text = config_with_goals(
        "tiny-fpm.toml",
        &goals.join("goals.json"),
        "\ncheckpoint_every = 1\nkeep_checkpoints = 5",
    ) + "\n[tolerance]\nstart = 1000.0\nfactor = 0.5\nwindow = 1\n";
    let cfg = dir.path().join("tol.toml");
    std::fs::write(&cfg, text).unwrap();
    let full = dir.path().join("full");
    let out = run_ok(&mut fpm(&cfg, &full));
    assert!(out.contains("tolerances tightened"), "{out}");
    let metrics = std::fs::read_to_string(full.join("metrics.jsonl")).unwrap();
    let used: Vec<f64> = metrics
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            assert_eq!(
                v["success_rate"], 1.0,
                "every episode succeeds at 1000 ε: {l}"
            );
            v["tolerance"].as_f64().unwrap()
        })
        .collect();
    assert_eq!(used, [1000.0, 500.0, 250.0]);
    // The final evaluation uses the paper's tolerances: an untrained policy does not succeed.
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(full.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval["successes"], 0, "{eval}");
    // Resumed from iteration 1's checkpoint (what a run killed after it leaves).
    let cut = dir.path().join("cut");
    std::fs::create_dir_all(cut.join("checkpoints")).unwrap();
    for f in ["config.toml", "metrics.jsonl"] {
        std::fs::copy(full.join(f), cut.join(f)).unwrap();
    }
    let src = full.join("checkpoints/iter-000001");
    let dst = cut.join("checkpoints/iter-000001");
    std::fs::create_dir_all(&dst).unwrap();
    for f in ["model.safetensors", "state.json"] {
        std::fs::copy(src.join(f), dst.join(f)).unwrap();
    }
    let out = run_ok(fpm(&cfg, &cut).arg("--resume"));
    assert!(out.contains("resuming at iteration 2"), "{out}");
    assert_eq!(
        std::fs::read_to_string(cut.join("metrics.jsonl")).unwrap(),
        metrics
    );
    assert_eq!(
        eval_without_wall_time(&cut.join("eval.json")),
        eval_without_wall_time(&full.join("eval.json"))
    );
    // A multiplier below 1 is refused by name.
    std::fs::write(
        &cfg,
        std::fs::read_to_string(&cfg)
            .unwrap()
            .replace("start = 1000.0", "start = 0.5"),
    )
    .unwrap();
    let out = fpm(&cfg, dir.path().join("bad")).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("tolerance.start") && err.contains("tol.toml"),
        "{err}"
    );
}

/// The goal curriculum: with tolerances so wide that every episode succeeds, the tolerance
/// curriculum comes down to 1 ε, then the goal level goes up and restarts the tolerances; the
/// metrics log the level and the goals trained; a run resumed after the level went up ends with
/// the same metrics and evaluation; a last level short of the goals is refused by name.
#[test]
fn the_goal_curriculum_takes_in_goals_at_1_eps_and_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let goals = smoke_goals(dir.path());
    let text = config_with_goals(
        "tiny-fpm.toml",
        &goals.join("goals.json"),
        "\ncheckpoint_every = 1\nkeep_checkpoints = 5",
    )
        + "\n[env.reward]\neps_position = 1000.0\neps_rotation = 1000.0\neps_joints = 1000.0\n\
         \n[tolerance]\nstart = 2.0\nfactor = 0.5\nwindow = 1\n\
         \n[goal_curriculum]\nlevels = [1, 1000]\nsuccess = 0.5\nwindow = 1\n";
    let cfg = dir.path().join("goals.toml");
    std::fs::write(&cfg, &text).unwrap();
    let full = dir.path().join("full");
    let out = run_ok(&mut fpm(&cfg, &full));
    assert!(out.contains("goal curriculum: level 1"), "{out}");
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(full.join("eval.json")).unwrap()).unwrap();
    let n = eval["goals"].as_u64().unwrap();
    assert!(n > 1, "the smoke goals are several: {eval}");
    let metrics = std::fs::read_to_string(full.join("metrics.jsonl")).unwrap();
    let rows: Vec<(f64, u64, u64)> = metrics
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            assert_eq!(v["success_rate"], 1.0, "every episode succeeds: {l}");
            (
                v["tolerance"].as_f64().unwrap(),
                v["goal_level"].as_u64().unwrap(),
                v["active_goals"].as_u64().unwrap(),
            )
        })
        .collect();
    // Iteration 1 at 2 ε tightens to 1 ε; iteration 2 at 1 ε moves to level 1 (all goals) and
    // restarts the tolerances at 2 ε for iteration 3.
    assert_eq!(rows, [(2.0, 0, 1), (1.0, 0, 1), (2.0, 1, n)]);
    // The evaluation covers every goal at every level.
    assert_eq!(eval["per_goal"].as_array().unwrap().len() as u64, n);
    // Resumed from iteration 2's checkpoint (after the level went up).
    let cut = dir.path().join("cut");
    std::fs::create_dir_all(cut.join("checkpoints")).unwrap();
    for f in ["config.toml", "metrics.jsonl"] {
        std::fs::copy(full.join(f), cut.join(f)).unwrap();
    }
    let src = full.join("checkpoints/iter-000002");
    let dst = cut.join("checkpoints/iter-000002");
    std::fs::create_dir_all(&dst).unwrap();
    for f in ["model.safetensors", "state.json"] {
        std::fs::copy(src.join(f), dst.join(f)).unwrap();
    }
    let out = run_ok(fpm(&cfg, &cut).arg("--resume"));
    assert!(out.contains("resuming at iteration 3"), "{out}");
    assert_eq!(
        std::fs::read_to_string(cut.join("metrics.jsonl")).unwrap(),
        metrics
    );
    assert_eq!(
        eval_without_wall_time(&cut.join("eval.json")),
        eval_without_wall_time(&full.join("eval.json"))
    );
    // A last level that leaves goals out is refused by name.
    std::fs::write(&cfg, text.replace("levels = [1, 1000]", "levels = [1]")).unwrap();
    let out = fpm(&cfg, dir.path().join("bad")).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("goal_curriculum.levels") && err.contains("goals.toml"),
        "{err}"
    );
}

/// MoEF's fine-tuning (`init_from`): an expert started from a finished run's final policy trains
/// differently from the same config from scratch (the source run itself), and a source with other network widths, or no finished run, is refused naming `init_from`.
#[test]
fn an_expert_fine_tuned_from_a_finished_run_starts_from_its_policy() {
    let dir = tempfile::tempdir().unwrap();
    let goals = smoke_goals(dir.path());
    let goals_json = goals.join("goals.json");
    let write = |name: &str, extra: &str, text_of: &dyn Fn(String) -> String| {
        let cfg = dir.path().join(format!("{name}.toml"));
        let text = text_of(config_with_goals("tiny-fpm.toml", &goals_json, extra));
        std::fs::write(&cfg, text).unwrap();
        cfg
    };
    let same = |t: String| t;
    let source = dir.path().join("source");
    run_ok(&mut fpm(write("source", "", &same), &source));
    let from = format!("\ninit_from = {:?}", source.display().to_string());
    let tuned = dir.path().join("tuned");
    let out = run_ok(&mut fpm(write("tuned", &from, &same), &tuned));
    assert!(out.contains("starting from the final policy of"), "{out}");
    let first = |r: &Path| -> serde_json::Value {
        let text = std::fs::read_to_string(r.join("metrics.jsonl")).unwrap();
        serde_json::from_str(text.lines().next().unwrap()).unwrap()
    };
    let (s, t) = (first(&source), first(&tuned));
    assert_eq!(s["iteration"], 1);
    assert_eq!(t["iteration"], 1);
    assert_ne!(s["mean_std"], t["mean_std"], "{s}\n{t}");
    assert_ne!(s["policy_loss"], t["policy_loss"], "{s}\n{t}");
    // Other widths, and a folder without a finished run, are refused by name.
    let wider = write("wider", &from, &|t: String| {
        t.replace("hidden = [32, 32]", "hidden = [32, 16]")
    });
    let out = fpm(&wider, dir.path().join("w")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("init_from") && err.contains("[32, 16]"),
        "{err}"
    );
    let missing = format!(
        "\ninit_from = {:?}",
        dir.path().join("nothing").display().to_string()
    );
    let out = fpm(write("missing", &missing, &same), dir.path().join("m"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("init_from"), "{err}");
}
