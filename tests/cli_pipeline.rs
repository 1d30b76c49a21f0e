//! The state-based pipeline from the CLI: `unidex stage --config` creates a run and lists its first
//! stage; a stage whose inputs are missing is refused; `unidex train --resume` killed with SIGKILL
//! inside GiGSL, the stages then ready run as separate `unidex stage` processes, and a second
//! `unidex train --resume` finish with a published policy byte-identical to an uninterrupted
//! in-process run; `unidex eval` and `unidex export` work on the pipeline run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::SafeTensors;
use unidex_runtime::PolicyBlob;
use unidex_trainer::pipeline::{run_pipeline, LockHolder, Manifest, PipelineOptions, LOCK_FILE};
use unidex_trainer::train::{Quiet, RunDir, TrainConfig};

mod common;
use common::{kill_when_exists, run_ok, unidex};

/// The published policy: every tensor of its `model.safetensors` (networks and Adam) with the
/// file's metadata (file bytes differ between processes only in the metadata's key order), and its
/// `state.json` without the timing.
fn published(
    run: &Path,
) -> (
    BTreeMap<String, Vec<u8>>,
    BTreeMap<String, String>,
    serde_json::Value,
) {
    let dir = RunDir::new(run)
        .latest()
        .unwrap()
        .expect("a published policy");
    let mut state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("state.json")).unwrap()).unwrap();
    state.as_object_mut().unwrap().remove("wall_s");
    let bytes = std::fs::read(dir.join("model.safetensors")).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta = header.metadata().clone().unwrap().into_iter().collect();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let tensors = st
        .tensors()
        .into_iter()
        .map(|(name, v)| (name, v.data().to_vec()))
        .collect();
    (tensors, meta, state)
}

#[test]
fn a_killed_pipeline_with_stages_run_apart_resumes_to_the_same_policy() {
    let dir = tempfile::tempdir().unwrap();
    // The tiny pipeline with longer specialists, so the kill lands inside GiGSL.
    let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/configs/tiny-pipeline.toml");
    let mut cfg = TrainConfig::from_toml_file(&tiny).unwrap();
    cfg.pipeline.as_mut().unwrap().specialist_iterations = 40;
    let cfg_path = dir.path().join("pipeline.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let (reference, run) = (dir.path().join("reference"), dir.path().join("run"));
    let s = run_pipeline(&cfg, &reference, &PipelineOptions::default(), &mut Quiet).unwrap();
    assert!(s.finished);

    let out = run_ok(
        unidex()
            .args(["stage", "--run"])
            .arg(&run)
            .arg("--config")
            .arg(&cfg_path),
    );
    assert_eq!(out.trim(), "001-geometry");
    let o = unidex()
        .args(["stage", "--stage", "gigsl1-distill", "--run"])
        .arg(&run)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("001-geometry must finish first"),
        "{err}"
    );

    let child = unidex()
        .args(["train", "--resume", "--out"])
        .arg(&run)
        .spawn()
        .unwrap();
    let specialist: PathBuf = run.join("stages/007-gigsl1-specialist-00/checkpoints");
    kill_when_exists(child, &specialist, "no specialist checkpoint appeared");
    let m = Manifest::load(&run).unwrap().unwrap();
    assert!(!m.finished, "the run was not interrupted");
    assert!(m.get("006-eval-sg1").is_some());
    // The killed process still holds the specialist's lock; the `unidex stage` below finds its
    // holder gone and takes the lock over.
    let lock = run.join("stages/007-gigsl1-specialist-00").join(LOCK_FILE);
    let holder: LockHolder = serde_json::from_slice(&std::fs::read(&lock).unwrap()).unwrap();
    assert!(!holder.alive(), "{holder:?}");

    let ready = run_ok(unidex().args(["stage", "--run"]).arg(&run));
    let ready: Vec<&str> = ready.lines().collect();
    println!("ready after the kill: {ready:?}");
    assert!(
        !ready.is_empty() && ready.iter().all(|n| n.contains("gigsl1-")),
        "{ready:?}"
    );
    for name in &ready {
        let out = run_ok(unidex().args(["stage", "--stage", name, "--run"]).arg(&run));
        assert!(out.starts_with(name), "{out}");
        assert!(!run.join("stages").join(name).join(LOCK_FILE).exists());
    }
    let out = run_ok(unidex().args(["train", "--resume", "--out"]).arg(&run));
    assert!(out.contains("**SG_3 (final)**"), "{out}");
    let (a, b) = (published(&reference), published(&run));
    assert_eq!(
        a.0.keys().collect::<Vec<_>>(),
        b.0.keys().collect::<Vec<_>>()
    );
    for (name, bytes) in &a.0 {
        assert!(bytes == &b.0[name], "tensor {name} differs");
    }
    assert_eq!(a.1, b.1, "metadata");
    assert_eq!(a.2, b.2, "state.json");

    // A run forked from it at its second distillation, with the same config, computes only the
    // stages from there on and publishes the same policy; --fork needs --fork-at.
    let fork = dir.path().join("fork");
    let out = run_ok(
        unidex()
            .args(["train", "--fork-at", "gigsl2-distill", "--config"])
            .arg(&cfg_path)
            .arg("--out")
            .arg(&fork)
            .arg("--fork")
            .arg(&run),
    );
    assert!(
        out.contains("forked 12 stages") && out.contains("difference from the source: none"),
        "{out}"
    );
    assert!(out.contains("14 stages (2 run by this call)"), "{out}");
    assert_eq!(published(&run).0, published(&fork).0);
    let o = unidex()
        .args(["train", "--config"])
        .arg(&cfg_path)
        .arg("--out")
        .arg(dir.path().join("fork2"))
        .arg("--fork")
        .arg(&run)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--fork-at"), "{err}");

    // A done stage reports its record.
    let out = run_ok(
        unidex()
            .args(["stage", "--stage", "gigsl1-distill", "--run"])
            .arg(&run),
    );
    assert!(
        out.starts_with("009-gigsl1-distill: 32 DAgger iterations"),
        "{out}"
    );

    let out = run_ok(unidex().args(["eval", "--run"]).arg(&run));
    assert!(out.contains("| unseen categories |"), "{out}");
    // SG_1 by its checkpoint folder gives the table of its eval stage; --rotations multiplies the
    // episodes (2 objects per split × 3 poses).
    let level = run.join("stages/005-level-1/checkpoints");
    let sg1 = std::fs::read_dir(&level)
        .unwrap()
        .map(|e| e.unwrap().path())
        .max()
        .unwrap();
    let table = |text: &str| -> Vec<String> {
        text.lines()
            .filter(|l| l.starts_with('|'))
            .map(String::from)
            .collect()
    };
    let out = run_ok(
        unidex()
            .args(["eval", "--run"])
            .arg(&run)
            .arg("--checkpoint")
            .arg(&sg1),
    );
    let stage = std::fs::read_to_string(run.join("stages/006-eval-sg1/eval.md")).unwrap();
    assert_eq!(table(&out), table(&stage), "{out}");
    let out = run_ok(
        unidex()
            .args(["eval", "--rotations", "3", "--run"])
            .arg(&run)
            .arg("--checkpoint")
            .arg(&sg1),
    );
    assert!(out.contains("| train | 6 |"), "{out}");
    let missing = unidex()
        .args(["eval", "--run"])
        .arg(&run)
        .arg("--checkpoint")
        .arg(level.join("iter-999999"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(
        !missing.status.success() && err.contains("--checkpoint"),
        "{err}"
    );
    let blob = dir.path().join("policy.udx");
    run_ok(
        unidex()
            .args(["export", "--calibration-episodes", "1", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&blob),
    );
    PolicyBlob::parse(&std::fs::read(&blob).unwrap()).unwrap();
}

/// `--executor slurm` needs a `[pipeline]` config, and the Slurm flags need `--executor slurm`.
#[test]
fn the_slurm_flags_are_refused_where_they_do_not_apply() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (args, expected) in [
        (
            vec![
                "--config",
                "assets/configs/tiny.toml",
                "--executor",
                "slurm",
            ],
            "has none",
        ),
        (
            vec![
                "--config",
                "assets/configs/tiny-pipeline.toml",
                "--sbatch-arg=--partition=x",
            ],
            "--sbatch-arg and --slurm-bin need --executor slurm",
        ),
        (
            vec![
                "--config",
                "assets/configs/tiny-pipeline.toml",
                "--executor",
                "slurm",
                "--poll-s",
                "0",
            ],
            "--poll-s",
        ),
    ] {
        let o = unidex()
            .current_dir(root)
            .arg("train")
            .args(&args)
            .arg("--out")
            .arg(dir.path().join("r"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(expected),
            "{args:?}: {err}"
        );
        assert!(
            !dir.path().join("r").exists(),
            "{args:?} created the run folder"
        );
    }
}
