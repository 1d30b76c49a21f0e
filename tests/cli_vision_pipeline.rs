//! The vision stages of a pipeline (`[pipeline.vision]`, `assets/configs/tiny-vision-pipeline.toml`)
//! from the CLI: a run killed with SIGKILL inside VG_1's distillation and again inside a vision
//! specialist, the specialists then run as separate `unidex stage` processes, and a last `unidex
//! train --resume` end with every vision student and the published policy bit-identical to an
//! uninterrupted in-process run; the vision generalists are rows of `eval.md`'s Table 1 and of
//! `vision.json`; every specialist keeps VG_1's backbone.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use unidex_trainer::pipeline::{run_pipeline, Manifest, PipelineOptions, LOCK_FILE};
use unidex_trainer::train::{Quiet, TrainConfig};

mod common;
use common::{kill_when_exists, run_ok, tensors, unidex};

#[test]
fn a_vision_pipeline_killed_inside_a_distillation_and_a_specialist_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let tiny =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/configs/tiny-vision-pipeline.toml");
    let mut cfg = TrainConfig::from_toml_file(&tiny).unwrap();
    // Longer vision specialists, so the second kill lands inside one.
    let v = cfg.pipeline.as_mut().unwrap().vision.as_mut().unwrap();
    v.gigsl.specialist.iterations = 40;
    let cfg_path = dir.path().join("vision-pipeline.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let (reference, run) = (dir.path().join("reference"), dir.path().join("run"));
    let s = run_pipeline(&cfg, &reference, &PipelineOptions::default(), &mut Quiet).unwrap();
    assert!(s.finished);
    let names: Vec<&str> = s.stages.iter().map(String::as_str).collect();
    assert_eq!(
        &names[14..],
        [
            "015-vision-distill",
            "016-eval-vg1",
            "017-vgigsl1-specialist-00",
            "018-vgigsl1-specialist-01",
            "019-vgigsl1-distill",
            "020-eval-vg2",
        ],
        "{names:?}"
    );
    assert_eq!(
        s.vision.iter().map(|g| g.name.as_str()).collect::<Vec<_>>(),
        ["VG_1", "VG_2"]
    );

    // Killed inside VG_1's distillation (its first checkpoint written, 12 updates to go).
    let child = unidex()
        .args(["train", "--config"])
        .arg(&cfg_path)
        .arg("--out")
        .arg(&run)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let distill = run.join("stages/015-vision-distill");
    kill_when_exists(
        child,
        &distill.join("checkpoints/update-000004"),
        "no checkpoint of the vision distillation appeared",
    );
    assert!(!distill.join("result.json").exists(), "the kill came late");
    // Resumed, and killed again inside the first vision specialist.
    let child = unidex()
        .args(["train", "--resume", "--out"])
        .arg(&run)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let specialist: PathBuf = run.join("stages/017-vgigsl1-specialist-00");
    kill_when_exists(
        child,
        &specialist.join(LOCK_FILE),
        "the vision specialist never started",
    );
    assert!(
        !specialist.join("result.json").exists(),
        "the kill came late"
    );
    let m = Manifest::load(&run).unwrap().unwrap();
    assert!(m.get("015-vision-distill").is_some() && m.get("016-eval-vg1").is_some());
    assert!(!m.finished);

    // The specialists as separate processes, then the rest.
    let ready = run_ok(unidex().args(["stage", "--run"]).arg(&run));
    let ready: Vec<&str> = ready.lines().collect();
    assert!(
        !ready.is_empty() && ready.iter().all(|n| n.contains("vgigsl1-specialist-")),
        "{ready:?}"
    );
    for name in &ready {
        let out = run_ok(unidex().args(["stage", "--stage", name, "--run"]).arg(&run));
        assert!(out.starts_with(name), "{out}");
    }
    let out = run_ok(unidex().args(["train", "--resume", "--out"]).arg(&run));
    assert!(out.contains("| VG_2 | 019-vgigsl1-distill |"), "{out}");

    for stage in [
        "015-vision-distill",
        "017-vgigsl1-specialist-00",
        "018-vgigsl1-specialist-01",
        "019-vgigsl1-distill",
    ] {
        for file in ["student.safetensors", "critic.safetensors"] {
            let path = format!("stages/{stage}/{file}");
            assert!(
                tensors(&reference.join(&path)) == tensors(&run.join(&path)),
                "{path} differs from the uninterrupted run"
            );
        }
        let path = format!("stages/{stage}/student_norm.json");
        assert_eq!(
            std::fs::read(reference.join(&path)).unwrap(),
            std::fs::read(run.join(&path)).unwrap(),
            "{path}"
        );
    }
    for file in ["eval.md", "vision.json"] {
        assert_eq!(
            std::fs::read_to_string(reference.join(file)).unwrap(),
            std::fs::read_to_string(run.join(file)).unwrap(),
            "{file}"
        );
    }
    // The specialists fine-tune with VG_1's backbone frozen; VG_2's distillation moves it.
    let vg1 = tensors(&run.join("stages/015-vision-distill/student.safetensors"));
    let spec = tensors(&run.join("stages/018-vgigsl1-specialist-01/student.safetensors"));
    let vg2 = tensors(&run.join("stages/019-vgigsl1-distill/student.safetensors"));
    let backbone = |t: &BTreeMap<String, Vec<u8>>| -> Vec<Vec<u8>> {
        t.iter()
            .filter(|(n, _)| n.starts_with("model.backbone."))
            .map(|(_, d)| d.clone())
            .collect()
    };
    assert!(!backbone(&vg1).is_empty());
    assert_eq!(backbone(&vg1), backbone(&spec));
    assert_ne!(backbone(&vg1), backbone(&vg2));
    // The report knows the vision stages.
    run_ok(unidex().args(["report", "--run"]).arg(&run));
    let report = std::fs::read_to_string(run.join("report/report.md")).unwrap();
    assert!(report.contains("vision specialist"), "{report}");
    assert!(report.contains("| `020-eval-vg2` |"), "{report}");
}

/// A refused value of `[pipeline.vision]` names its field and the file.
#[test]
fn a_bad_vision_stage_setting_names_its_field() {
    let dir = tempfile::tempdir().unwrap();
    let tiny =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/configs/tiny-vision-pipeline.toml");
    let text = std::fs::read_to_string(tiny).unwrap().replace(
        "learning_rate = 1e-3\n\n[pipeline.vision.gigsl]",
        "learning_rate = 1e-3\nbeta = 0.5\n\n[pipeline.vision.gigsl]",
    );
    assert!(text.contains("beta = 0.5"));
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, text).unwrap();
    let o = unidex()
        .args(["train", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.path().join("r"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("pipeline.vision.dagger.beta")
            && err.contains("bad.toml"),
        "{err}"
    );
}

/// The vision stages added to a finished state pipeline by `--fork … --fork-at vision-distill`
/// with the same config plus `[pipeline.vision]`: the state stages are copied (the two configs
/// give them the same seeds), the vision stages computed, and every vision student equals the
/// one of a run made with the vision config from the start.
#[test]
fn a_finished_pipeline_gets_its_vision_stages_by_a_fork() {
    let dir = tempfile::tempdir().unwrap();
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/configs");
    let (state, direct, fork) = (
        dir.path().join("state"),
        dir.path().join("direct"),
        dir.path().join("fork"),
    );
    for (config, out) in [
        ("tiny-pipeline.toml", &state),
        ("tiny-vision-pipeline.toml", &direct),
    ] {
        run_ok(
            unidex()
                .args(["train", "--config"])
                .arg(configs.join(config))
                .arg("--out")
                .arg(out),
        );
    }
    let out = run_ok(
        unidex()
            .args(["train", "--fork-at", "vision-distill", "--config"])
            .arg(configs.join("tiny-vision-pipeline.toml"))
            .arg("--out")
            .arg(&fork)
            .arg("--fork")
            .arg(&state),
    );
    assert!(out.contains("forked 14 stages"), "{out}");
    assert!(out.contains("20 stages (6 run by this call)"), "{out}");
    for stage in ["015-vision-distill", "019-vgigsl1-distill"] {
        let path = format!("stages/{stage}/student.safetensors");
        assert!(
            tensors(&direct.join(&path)) == tensors(&fork.join(&path)),
            "{path}"
        );
    }
}
