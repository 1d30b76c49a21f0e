//! `unidex demos` and `unidex diffusion` end to end on the smoke configs: demonstrations that
//! replay bit-exactly, the student and BC trained and evaluated beside the teacher, a run killed
//! with SIGKILL and resumed that ends bit-identical to an uninterrupted one.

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

fn diffusion_config(dir: &Path, teacher: &Path, steps: usize) -> PathBuf {
    let text = std::fs::read_to_string(config("tiny-diffusion.toml")).unwrap();
    let text = text
        .replace(
            "teacher = \"runs/tiny\"",
            &format!("teacher = {:?}", teacher.display().to_string()),
        )
        .replace("steps = 60\n", &format!("steps = {steps}\n"));
    let cfg = dir.join(format!("diffusion-{steps}.toml"));
    std::fs::write(&cfg, text).unwrap();
    cfg
}

#[test]
fn diffusion_run_evaluates_four_policies_and_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    let cfg = diffusion_config(dir.path(), &teacher, 60);
    let a = dir.path().join("a");
    run_ok(
        unidex()
            .args(["diffusion", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&a),
    );
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval["demos"].as_u64(), Some(12), "{eval}"); // 6 tasks × 2 kept
    for who in ["diffusion", "diffusion_runtime", "bc", "dagger", "teacher"] {
        let rows = eval[who].as_array().unwrap();
        assert_eq!(rows.len(), 3, "{who}: {eval}");
        assert!(
            rows.iter().all(|r| r["episodes"].as_u64().unwrap() > 0),
            "{eval}"
        );
    }
    // The golden vectors: the runtime reproduces every int8 sample bit for bit.
    let golden: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("student.golden.json")).unwrap()).unwrap();
    let cases = golden["cases"].as_array().unwrap();
    assert!(!cases.is_empty());
    {
        let bytes = std::fs::read(a.join("student.udxd")).unwrap();
        let blob = unidex_runtime::diffusion::DiffusionBlob::parse(&bytes).unwrap();
        let mut scratch = Box::new(unidex_runtime::diffusion::DiffusionScratch::new());
        for c in cases {
            let floats = |k: &str| -> Vec<f32> {
                c[k].as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap() as f32)
                    .collect()
            };
            let mut got = vec![0.0f32; floats("int8").len()];
            unidex_runtime::diffusion::reference_sample(
                &blob,
                &floats("frames"),
                golden["seed"].as_u64().unwrap(),
                c["index"].as_u64().unwrap(),
                &mut scratch,
                &mut got,
            )
            .unwrap();
            assert_eq!(got, floats("int8"));
        }
    }
    // The exported int8 student parses and samples in the runtime.
    let bytes = std::fs::read(a.join("student.udxd")).unwrap();
    let blob = unidex_runtime::diffusion::DiffusionBlob::parse(&bytes).unwrap();
    assert_eq!(blob.dims().steps, 4);
    let mut scratch = Box::new(unidex_runtime::diffusion::DiffusionScratch::new());
    let mut s = unidex_runtime::diffusion::DiffusionSampler::new(
        blob,
        unidex_runtime::VerifiedKernel::PORTABLE,
        &mut scratch,
        1,
        unidex_runtime::diffusion::DEFAULT_UNIT_MACS,
    );
    s.push_observation(&vec![0.0; blob.dims().n_obs], true)
        .unwrap();
    s.begin().unwrap();
    s.finish();
    assert!(s.sequence().unwrap().iter().all(|a| a.abs() <= 1.0));
    // `unidex rollout` runs the exported student through the runtime's sampler in the teacher's
    // env: the same seed gives the same episodes, and a recorded one replays bit-exactly.
    let student = a.join("student.udxd");
    let record = dir.path().join("roll").join("ep.mcap");
    std::fs::create_dir_all(record.parent().unwrap()).unwrap();
    let rollout = |record: Option<&std::path::Path>| {
        let mut cmd = unidex();
        cmd.args(["rollout", "--policy"]).arg(&student).args([
            "--episodes",
            "2",
            "--categories",
            "box",
        ]);
        if let Some(r) = record {
            cmd.arg("--record").arg(r);
        }
        let text = run_ok(&mut cmd);
        text.lines()
            .map(|l| l.split(" -> ").next().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    let first = rollout(Some(&record));
    assert!(first.iter().any(|l| l.starts_with("success ")), "{first:?}");
    assert_eq!(first, rollout(None));
    let out = run_ok(
        unidex()
            .arg("replay")
            .arg(record.with_file_name("ep-000.mcap")),
    );
    assert!(out.contains("replayed bit-exactly"), "{out}");
    // In the 1 kHz software-in-the-loop host the sampler spreads over the ticks of each policy
    // period and every command passes the safety layer.
    let sil = run_ok(
        unidex()
            .args(["sil", "--policy"])
            .arg(&student)
            .args(["--episodes", "1"]),
    );
    assert!(
        sil.contains("every command inside the limits: yes"),
        "{sil}"
    );
    assert!(!sil.contains("policy on 0 "), "{sil}");
    // Every demonstration replays bit-exactly.
    let demo = a.join("demos/task-0000-00.mcap");
    let out = run_ok(unidex().arg("replay").arg(&demo));
    assert!(out.contains("replayed bit-exactly"), "{out}");
    // A finished run is not overwritten.
    let again = unidex()
        .args(["diffusion", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&a)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds"));

    // Killed after its first student checkpoint and resumed, a longer run ends with the same bits
    // as an uninterrupted one.
    let long = diffusion_config(dir.path(), &teacher, 3000);
    let (b, c) = (dir.path().join("b"), dir.path().join("c"));
    run_ok(
        unidex()
            .args(["diffusion", "--config"])
            .arg(&long)
            .arg("--out")
            .arg(&b),
    );
    let child = unidex()
        .args(["diffusion", "--config"])
        .arg(&long)
        .arg("--out")
        .arg(&c)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    kill_when_exists(
        child,
        &c.join("student.safetensors"),
        "no student checkpoint appeared",
    );
    assert!(
        !c.join("eval.json").exists(),
        "the kill landed after the run had finished"
    );
    run_ok(
        unidex()
            .args(["diffusion", "--config"])
            .arg(&long)
            .arg("--out")
            .arg(&c),
    );
    assert_same_files(
        &b,
        &c,
        &[
            "eval.json",
            "metrics.jsonl",
            "student.safetensors",
            "student_ema.safetensors",
            "student.udxd",
            "bc.safetensors",
            "dagger.safetensors",
            "obs_norm.json",
        ],
        "the resumed and the uninterrupted run",
    );
}

#[test]
fn unidex_train_on_a_diffusion_config_runs_the_diffusion_student() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    let cfg = diffusion_config(dir.path(), &teacher, 20);
    // Sampled with 2 of its 4 steps (`sampling_steps`): the evaluated and exported student.
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(
        &cfg,
        text.replace(
            "diffusion_steps = 4\n",
            "diffusion_steps = 4\nsampling_steps = 2\n",
        ),
    )
    .unwrap();
    let out = dir.path().join("d");
    run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out),
    );
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval["diffusion"].as_array().unwrap().len(), 3, "{eval}");
    let bytes = std::fs::read(out.join("student.udxd")).unwrap();
    let blob = unidex_runtime::diffusion::DiffusionBlob::parse(&bytes).unwrap();
    assert_eq!(blob.dims().steps, 2, "two denoiser passes per sample");
    let md = std::fs::read_to_string(out.join("eval.md")).unwrap();
    assert!(md.contains("4 DDPM steps, sampled with 2"), "{md}");
}

#[test]
fn demos_command_writes_replayable_logs_and_refuses_a_finished_set() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    let out = dir.path().join("demos");
    let text = run_ok(
        unidex()
            .args(["demos", "--policy"])
            .arg(&teacher)
            .arg("--out")
            .arg(&out)
            .args(["--per-task", "1", "--attempts", "1"]),
    );
    // The tiny teacher never succeeds in 16 steps: no episode is kept, and it says so.
    assert!(text.contains("kept 0 episodes"), "{text}");
    assert!(out.join("complete").exists());
    let again = unidex()
        .args(["demos", "--policy"])
        .arg(&teacher)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds"));
}

/// Demos with noise injection: the executed (noisy) actions replay bit-exactly, and each step's label
/// on `/unidex/teacher_action` is the teacher's clean action, which differs from the executed one.
#[test]
fn noisy_demos_replay_and_carry_the_clean_teacher_labels() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    let cfg = diffusion_config(dir.path(), &teacher, 20);
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "keep_failures = true",
        "keep_failures = true\naction_noise = 0.3",
    );
    std::fs::write(&cfg, text).unwrap();
    let out = dir.path().join("noisy");
    run_ok(
        unidex()
            .args(["diffusion", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out),
    );
    let demo = out.join("demos/task-0000-00.mcap");
    let replay = run_ok(unidex().arg("replay").arg(&demo));
    assert!(replay.contains("replayed bit-exactly"), "{replay}");
    let log = unidex_sim::record::EpisodeLog::read(&demo).unwrap();
    assert_eq!(log.teacher_actions.len(), log.steps.len());
    assert_eq!(log.observations.len(), log.steps.len() + 1);
    let differs = log
        .steps
        .iter()
        .filter(|s| log.teacher_actions[&s.step] != s.action)
        .count();
    assert!(
        differs > log.steps.len() / 2,
        "{differs} of {}",
        log.steps.len()
    );
}

/// A geometry-aware teacher: its demos are taken with its tasks' z fed to it (the logs keep zeros in
/// the geometry slot, as every episode log does, and replay bit-exactly), the students learn
/// without z, and the teacher rows are exactly its own evaluation.
#[test]
fn a_geometry_aware_teacher_gives_demos_and_is_evaluated_with_its_own_z() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_geometry_teacher(dir.path());
    let cfg = diffusion_config(dir.path(), &teacher, 20);
    let out = dir.path().join("geo");
    run_ok(
        unidex()
            .args(["diffusion", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out),
    );
    assert_teacher_rows_are_its_own(&teacher, &out.join("eval.json"));
    let demo = out.join("demos/task-0000-00.mcap");
    let replay = run_ok(unidex().arg("replay").arg(&demo));
    assert!(replay.contains("replayed bit-exactly"), "{replay}");
    let log = unidex_sim::record::EpisodeLog::read(&demo).unwrap();
    let geometry = unidex_sim::observation::layout::GEOMETRY;
    assert!(log
        .observations
        .values()
        .all(|o| o[geometry.clone()].iter().all(|&v| v == 0.0)));
}

/// The committed diffusion configs parse (the must-show run's `diffusion-ppo-box.toml`, with its
/// DAgger baseline on, the smoke one, and the sampling-steps studies').
#[test]
fn the_committed_diffusion_configs_parse() {
    for name in ["tiny-diffusion.toml", "diffusion-ppo-box.toml"] {
        let cfg = unidex_trainer::diffusion::DiffusionRunConfig::from_toml_file(&config(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(cfg.dagger.enabled, "{name}");
    }
    // The sampling-steps study's config (scripts/diffusion-respacing.sh): no BC, no DAgger, and
    // no `sampling_steps` of its own (the script adds it per S).
    for name in ["diffusion-one-task.toml", "diffusion-quick.toml"] {
        let cfg = unidex_trainer::diffusion::DiffusionRunConfig::from_toml_file(&config(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            !cfg.bc.enabled && !cfg.dagger.enabled && cfg.sampling_steps.is_none(),
            "{name}"
        );
    }
    // More sampling steps than diffusion steps is refused by name.
    let text = std::fs::read_to_string(config("tiny-diffusion.toml"))
        .unwrap()
        .replace(
            "diffusion_steps = 4\n",
            "diffusion_steps = 4\nsampling_steps = 5\n",
        );
    let err = unidex_trainer::diffusion::DiffusionRunConfig::from_toml_str(&text, "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("sampling_steps") && err.contains("bad.toml"),
        "{err}"
    );
}
