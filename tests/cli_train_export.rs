//! The trainer's CLI end to end on the smoke config: `unidex train` (killed with SIGKILL and resumed
//! to the same weights as an uninterrupted run), `unidex export` (blob + golden vectors checked against
//! the runtime on every kernel), `unidex rollout --policy` through the runtime controller, and replay.

use std::path::{Path, PathBuf};

use unidex_runtime::{InferenceScratch, Kernel, PolicyBlob};
use unidex_trainer::export::GoldenVectors;
use unidex_trainer::nn::Parameters;
use unidex_trainer::train::{RunDir, TrainConfig};

mod common;
use common::{kill_when_exists, run_ok, unidex};

fn tiny_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/configs/tiny.toml")
}

fn weight_bits(run: &Path) -> Vec<u32> {
    let (_, ac, _) = RunDir::new(run).load_policy().unwrap();
    let mut bits = Vec::new();
    ac.visit_params("", &mut |_, p| {
        bits.extend(p.value.as_slice().iter().map(|v| v.to_bits()))
    });
    bits
}

#[test]
fn train_killed_and_resumed_matches_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    // The smoke config, long enough that the kill lands mid-run.
    let mut cfg = TrainConfig::from_toml_file(&tiny_path()).unwrap();
    cfg.train.iterations = 400;
    cfg.train.evaluate = false;
    let cfg_path = dir.path().join("long.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let (full, killed) = (dir.path().join("full"), dir.path().join("killed"));

    let child = unidex()
        .args(["train", "--config"])
        .arg(&cfg_path)
        .arg("--out")
        .arg(&killed)
        .spawn()
        .unwrap();
    let first = RunDir::new(&killed).checkpoint_path(8);
    kill_when_exists(child, &first, "no checkpoint appeared");
    let done = RunDir::new(&killed).checkpoint_iterations().unwrap();
    assert!(
        done.last().is_some_and(|&i| i < cfg.train.iterations),
        "the run was not interrupted: {done:?}"
    );
    run_ok(unidex().args(["train", "--resume", "--out"]).arg(&killed));
    run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(&cfg_path)
            .arg("--out")
            .arg(&full),
    );
    assert_eq!(weight_bits(&full), weight_bits(&killed));
}

#[test]
fn train_export_and_roll_out_through_the_runtime() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let out = run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(tiny_path())
            .arg("--out")
            .arg(&run),
    );
    assert!(out.contains("| train |"), "{out}");
    assert!(run.join("eval.md").exists() && run.join("metrics.jsonl").exists());
    assert!(run.join("learning_curve.png").exists());
    std::fs::remove_file(run.join("learning_curve.png")).unwrap();
    let out = run_ok(unidex().args(["plot", "--run"]).arg(&run));
    assert!(out.contains("8 iterations plotted"), "{out}");
    assert!(run.join("learning_curve.png").exists());
    let out = run_ok(unidex().args(["eval", "--run"]).arg(&run));
    assert!(
        out.contains("| unseen categories |") && out.contains("iteration 8"),
        "{out}"
    );

    let blob_path = dir.path().join("policy.udx");
    run_ok(
        unidex()
            .args(["export", "--calibration-episodes", "2", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&blob_path),
    );
    let bytes = std::fs::read(&blob_path).unwrap();
    let golden: GoldenVectors =
        serde_json::from_slice(&std::fs::read(dir.path().join("policy.golden.json")).unwrap())
            .unwrap();
    assert!(!golden.inputs.is_empty());
    let blob = PolicyBlob::parse(&bytes).unwrap();
    // Every kernel this CPU has reproduces the trainer's integer reference bit for bit…
    for kernel in [Kernel::Portable, Kernel::Avx2, Kernel::Avx512Vnni] {
        let Ok(k) = kernel.verify() else { continue };
        let mut scratch = Box::new(InferenceScratch::<1024>::new());
        for (i, x) in golden.inputs.iter().enumerate() {
            let mut t = vec![0.0f32; blob.n_act()];
            scratch.forward(&blob, k, x, &mut t).unwrap();
            let bits: Vec<u32> = t.iter().map(|v| v.to_bits()).collect();
            assert_eq!(bits, golden.target_bits[i], "{kernel:?} input {i}");
        }
    }
    // …and stays within 3% of the half-range of the f32 policy.
    let mut scratch = Box::new(InferenceScratch::<1024>::new());
    for (i, x) in golden.inputs.iter().enumerate() {
        let mut t = vec![0.0f32; blob.n_act()];
        scratch
            .forward(&blob, Kernel::Portable.verify().unwrap(), x, &mut t)
            .unwrap();
        for (j, tj) in t.iter().enumerate() {
            let (scale, _) = blob.action_scaling(j);
            let err = (tj - golden.f32_targets[i][j]).abs() / scale;
            assert!(err <= 0.03, "input {i} channel {j}: {err}");
        }
    }

    let log = dir.path().join("roll.mcap");
    let out = run_ok(
        unidex()
            .args([
                "rollout",
                "--episodes",
                "1",
                "--categories",
                "box",
                "--policy",
            ])
            .arg(&blob_path)
            .arg("--record")
            .arg(&log),
    );
    assert!(out.contains("success"), "{out}");
    let out = run_ok(unidex().arg("replay").arg(&log));
    assert!(out.contains("replayed bit-exactly"), "{out}");
    // The f32 checkpoint runs too.
    run_ok(
        unidex()
            .args([
                "rollout",
                "--episodes",
                "1",
                "--categories",
                "box",
                "--policy",
            ])
            .arg(&run),
    );
    // A corrupted blob is a clear error naming the file.
    let bad = dir.path().join("bad.udx");
    let mut b = bytes.clone();
    b[100] ^= 0x40;
    std::fs::write(&bad, &b).unwrap();
    let o = unidex()
        .args(["rollout", "--episodes", "1", "--policy"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.udx"), "{err}");
}

/// Trains the tiny config with a small geometry encoder into `dir/run` and returns that folder.
fn train_tiny_geometry(dir: &Path) -> std::path::PathBuf {
    let mut text = std::fs::read_to_string(tiny_path()).unwrap();
    text.push_str(
        "\n[geometry]\nenabled = true\nsamples = 6\n\n[geometry.ae]\npoints = 32\nencoder = [16, 64]\ndecoder = [32]\nepochs = 3\nbatch = 4\n",
    );
    let cfg_path = dir.join("tiny-geometry.toml");
    std::fs::write(&cfg_path, &text).unwrap();
    let run = dir.join("run");
    run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(&cfg_path)
            .arg("--out")
            .arg(&run),
    );
    run
}

/// `unidex rollout --policy RUN_DIR` of a geometry-conditioned run computes each episode's `z` with
/// the run's frozen encoder: it runs, is deterministic, records MCAP that replays bit-exactly, and
/// it needs the encoder (a run folder without it is an error naming the file).
#[test]
fn a_geometry_run_rolls_out_with_its_encoders_z() {
    let dir = tempfile::tempdir().unwrap();
    let run = train_tiny_geometry(dir.path());
    let roll = |record: &Path| {
        run_ok(
            unidex()
                .args(["rollout", "--policy"])
                .arg(&run)
                .args([
                    "--categories",
                    "box",
                    "--episodes",
                    "2",
                    "--seed",
                    "5",
                    "--record",
                ])
                .arg(record),
        )
    };
    let a = roll(&dir.path().join("a.mcap"));
    let b = roll(&dir.path().join("b.mcap"));
    assert_eq!(
        a.replace("/a-", "/x-"),
        b.replace("/b-", "/x-"),
        "deterministic"
    );
    for k in 0..2 {
        let rec = dir.path().join(format!("a-{k:03}.mcap"));
        run_ok(unidex().arg("replay").arg(&rec));
        assert_eq!(
            std::fs::read(&rec).unwrap(),
            std::fs::read(dir.path().join(format!("b-{k:03}.mcap"))).unwrap()
        );
    }
    // Without its encoder the policy would see zeros in the geometry slot: such a run is refused.
    std::fs::rename(
        run.join("geometry/encoder.safetensors"),
        run.join("geometry/moved.safetensors"),
    )
    .unwrap();
    let out = unidex()
        .args(["rollout", "--policy"])
        .arg(&run)
        .args(["--categories", "box", "--episodes", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("encoder.safetensors"),
        "{err}"
    );
}

/// Issue 12 (4): the exported artefact of a geometry-conditioned run deploys on its own. `unidex
/// export` writes the blob, its golden vectors, the run's config and the frozen encoder; with the
/// run folder moved away, `rollout --policy policy.udx --record` computes z from them and the
/// recording replays bit-exactly. Without the encoder the rollout is refused, naming the file.
#[test]
fn an_exported_geometry_policy_deploys_from_its_folder_alone() {
    let dir = tempfile::tempdir().unwrap();
    let run = train_tiny_geometry(dir.path());
    let deploy = dir.path().join("deploy");
    let blob = deploy.join("policy.udx");
    let out = run_ok(
        unidex()
            .args(["export", "--calibration-episodes", "2", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&blob),
    );
    assert!(out.contains("policy.encoder.safetensors"), "{out}");
    for f in [
        "policy.udx",
        "policy.golden.json",
        "policy.run.toml",
        "policy.encoder.safetensors",
    ] {
        assert!(deploy.join(f).exists(), "{f}");
    }
    std::fs::rename(&run, dir.path().join("moved-away")).unwrap();
    let roll = |record: &Path| {
        run_ok(
            unidex()
                .args(["rollout", "--policy"])
                .arg(&blob)
                .args(["--categories", "box", "--episodes", "2", "--seed", "3"])
                .arg("--record")
                .arg(record),
        )
    };
    let a = roll(&deploy.join("a.mcap"));
    let b = roll(&deploy.join("b.mcap"));
    assert_eq!(
        a.replace("/a-", "/x-"),
        b.replace("/b-", "/x-"),
        "deterministic"
    );
    // The blob runs in the env it was trained in (the [env] of policy.run.toml: tiny.toml's
    // 16-step episodes), not in the defaults, unless --config names another.
    let with_env = |name: &str, text: &str| {
        let cfg = deploy.join(format!("{name}.toml"));
        std::fs::write(&cfg, text).unwrap();
        let out = run_ok(
            unidex()
                .args(["rollout", "--policy"])
                .arg(&blob)
                .args(["--categories", "box", "--episodes", "2", "--seed", "3"])
                .arg("--config")
                .arg(&cfg)
                .arg("--record")
                .arg(deploy.join(format!("{name}.mcap"))),
        );
        out.replace(&format!("/{name}-"), "/x-")
    };
    assert_eq!(
        a.replace("/a-", "/x-"),
        with_env("trained", "episode_length = 16\n")
    );
    assert_ne!(a.replace("/a-", "/x-"), with_env("defaults", ""));
    for k in 0..2 {
        run_ok(
            unidex()
                .arg("replay")
                .arg(deploy.join(format!("a-{k:03}.mcap"))),
        );
    }
    std::fs::remove_file(deploy.join("policy.encoder.safetensors")).unwrap();
    let out = unidex()
        .args(["rollout", "--policy"])
        .arg(&blob)
        .args(["--categories", "box", "--episodes", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("policy.encoder.safetensors"),
        "{err}"
    );
}
