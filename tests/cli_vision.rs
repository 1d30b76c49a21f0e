//! `unidex vision` end to end on the smoke configs: a tiny state teacher, the vision student
//! distilled from it, and the evaluation rows of both; the run is bit-reproducible.

use std::path::{Path, PathBuf};

mod common;
use common::{
    assert_same_files, assert_teacher_rows_are_its_own, kill_when_exists, run_ok,
    tiny_geometry_teacher, tiny_teacher, unidex,
};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/configs")
        .join(name)
}

/// `tiny-vision.toml` with its teacher set to `teacher`, written into `dir`.
fn vision_config(dir: &Path, teacher: &Path) -> PathBuf {
    vision_config_with(dir, teacher, "vision.toml", &[])
}

/// The same with lines of `replace` (`(from, to)`) replaced, written as `dir/name`.
fn vision_config_with(dir: &Path, teacher: &Path, name: &str, replace: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(config("tiny-vision.toml"))
        .unwrap()
        .replace(
            "teacher = \"runs/tiny\"",
            &format!("teacher = {:?}", teacher.display().to_string()),
        );
    for (from, to) in replace {
        assert!(text.contains(from), "tiny-vision.toml has no {from:?}");
        text = text.replace(from, to);
    }
    let cfg = dir.join(name);
    std::fs::write(&cfg, text).unwrap();
    cfg
}

#[test]
fn vision_distillation_writes_both_evaluations_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    let cfg = vision_config(dir.path(), &teacher);
    let run = |name: &str| {
        let out = dir.path().join(name);
        run_ok(
            unidex()
                .args(["vision", "--config"])
                .arg(&cfg)
                .arg("--out")
                .arg(&out),
        );
        out
    };
    let (a, b) = (run("a"), run("b"));
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("eval.json")).unwrap()).unwrap();
    for who in ["student", "teacher"] {
        let rows = eval[who].as_array().unwrap();
        assert_eq!(rows.len(), 3, "{who}: {eval}");
        assert!(
            rows.iter().all(|r| r["episodes"].as_u64().unwrap() > 0),
            "{eval}"
        );
    }
    let lines = std::fs::read_to_string(a.join("metrics.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 16);
    assert_same_files(
        &a,
        &b,
        &[
            "eval.json",
            "metrics.jsonl",
            "student.safetensors",
            "critic.safetensors",
            "student_norm.json",
        ],
        "two runs",
    );
    // With `eval_noise` the student is evaluated a second time on noisy clouds, same episodes;
    // the rows of the first evaluation are unchanged (the noise only enters the second one).
    let noisy_cfg = dir.path().join("vision-noisy.toml");
    std::fs::write(
        &noisy_cfg,
        std::fs::read_to_string(&cfg).unwrap()
            + "\n[eval_noise]\ndepth_sigma = 0.02\ndropout = 0.3\nseed = 4\n",
    )
    .unwrap();
    let noisy = dir.path().join("noisy");
    run_ok(
        unidex()
            .args(["vision", "--config"])
            .arg(&noisy_cfg)
            .arg("--out")
            .arg(&noisy),
    );
    let n: serde_json::Value =
        serde_json::from_slice(&std::fs::read(noisy.join("eval.json")).unwrap()).unwrap();
    assert_eq!(
        n["student"], eval["student"],
        "the clean rows stay the same"
    );
    let rows = n["student_noise"]["splits"].as_array().unwrap();
    assert_eq!(n["student_noise"]["noise"]["dropout"], 0.3);
    for (noisy, clean) in rows.iter().zip(eval["student"].as_array().unwrap()) {
        assert_eq!(noisy["episodes"], clean["episodes"]);
    }
    assert!(
        rows.iter()
            .zip(eval["student"].as_array().unwrap())
            .any(|(a, b)| a["mean_reward"] != b["mean_reward"]),
        "the noisy clouds change what the student does: {n}"
    );
    let md = std::fs::read_to_string(noisy.join("eval.md")).unwrap();
    assert!(
        md.contains("depth noise σ = 0.02 m and dropout 0.3"),
        "{md}"
    );
    // A finished run is not overwritten.
    let again = unidex()
        .args(["vision", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&a)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds"));
}

/// A geometry-aware teacher (its observation holds z = E(P_0)) is distilled with its own frozen
/// encoder: the vision run's teacher rows are exactly the teacher run's own evaluation, which they
/// would not be if its tasks lacked z.
#[test]
fn a_geometry_aware_teacher_is_evaluated_with_its_own_z() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_geometry_teacher(dir.path());
    let cfg = vision_config(dir.path(), &teacher);
    let out = dir.path().join("student");
    run_ok(
        unidex()
            .args(["vision", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out),
    );
    assert_teacher_rows_are_its_own(&teacher, &out.join("eval.json"));
}

/// A vision run killed (SIGKILL) after a checkpoint and run again with the same config and folder
/// resumes from it (student, Adam, normaliser, DAgger buffer, mid-episode envs, RNG) and ends with
/// the same bits as an uninterrupted run; another config in that folder is refused.
#[test]
fn a_killed_vision_run_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    // Checkpoints at updates 7, 14, ... fall inside episodes (tiny.toml's are longer than 7 steps)
    // and inside the value term's return windows (5 steps: the kill after update 14 leaves one
    // open since update 11).
    let cfg = vision_config_with(
        dir.path(),
        &teacher,
        "long.toml",
        &[
            ("updates = 16", "updates = 60\ncheckpoint_every = 7"),
            ("buffer = 64", "buffer = 64\ngae_horizon = 5"),
        ],
    );
    let vision = |out: &Path| {
        let mut c = unidex();
        c.args(["vision", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(out);
        c
    };
    let (full, killed) = (dir.path().join("full"), dir.path().join("killed"));
    run_ok(&mut vision(&full));
    let child = vision(&killed)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    kill_when_exists(
        child,
        &killed.join("checkpoints/update-000014"),
        "no second checkpoint appeared",
    );
    assert!(
        !killed.join("eval.json").exists(),
        "the kill landed after the run had finished"
    );
    let other = vision_config(dir.path(), &teacher);
    let refused = unidex()
        .args(["vision", "--config"])
        .arg(&other)
        .arg("--out")
        .arg(&killed)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("config.toml differs"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let resumed = vision(&killed).output().unwrap();
    assert!(resumed.status.success(), "{resumed:?}");
    assert!(
        String::from_utf8_lossy(&resumed.stdout).contains("resumed at update"),
        "the second run did not resume"
    );
    assert_same_files(
        &full,
        &killed,
        &[
            "eval.json",
            "metrics.jsonl",
            "student.safetensors",
            "critic.safetensors",
            "student_norm.json",
        ],
        "the resumed and the uninterrupted run",
    );
}

/// The committed vision configs parse (the must-show run's `vision-ppo-box.toml` and the smoke one).
#[test]
fn the_committed_vision_configs_parse() {
    for name in ["tiny-vision.toml", "vision-ppo-box.toml"] {
        let cfg = unidex_trainer::vision::VisionRunConfig::from_toml_file(&config(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(cfg.updates > 0, "{name}");
    }
}
