//! The state-based GiGSL pipeline end to end on `assets/configs/tiny-pipeline.toml`: every stage runs
//! and does its job (geometry → clustering → curriculum → SG_1 → specialists ⇄ distillation → SG_3);
//! a run stopped inside the autoencoder's fit, then mid-distillation, then mid-specialist, and
//! resumed each time — once with a worker pool of another size — ends with every tensor of every
//! stage bit-identical to an uninterrupted run; a resumed run refuses a different config.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use safetensors::SafeTensors;
use sha2::{Digest, Sha256};
use unidex_sim::objects::{LibraryConfig, ObjectLibrary, Split};
use unidex_sim::observation::GEOMETRY_DIM;
use unidex_trainer::cluster::Clustering;
use unidex_trainer::distill::DistillLabels;
use unidex_trainer::pipeline::{
    fork_pipeline, pipeline_curve, plot_pipeline_curves, run_pipeline, Learner, LevelRule,
    Manifest, PipelineOptions, StageResult, StopAt,
};
use unidex_trainer::train::{Quiet, RunDir, TrainConfig, WarmTeacher};

fn tiny() -> TrainConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny-pipeline.toml");
    TrainConfig::from_toml_file(&path).unwrap()
}

fn opts(resume: bool, stop_at: Option<(&str, usize)>) -> PipelineOptions {
    PipelineOptions {
        resume,
        stop_at: stop_at.map(|(stage, iteration)| StopAt {
            stage: stage.into(),
            iteration,
        }),
        ..PipelineOptions::default()
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("pipeline-tests")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.parent().unwrap()).unwrap();
    dir
}

/// The uninterrupted tiny pipeline, run once for all tests of this file.
fn reference() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let root = scratch("reference");
        let t0 = std::time::Instant::now();
        let s = run_pipeline(&tiny(), &root, &opts(false, None), &mut Quiet).unwrap();
        println!("tiny pipeline: {:.1} s", t0.elapsed().as_secs_f64());
        assert!(s.finished, "{s:?}");
        root
    })
}

/// `name → sha256` of every tensor's bytes in a safetensors file.
fn tensors(path: &Path) -> BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(name, v)| {
            let h: String = Sha256::digest(v.data())
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            (name, h)
        })
        .collect()
}

/// Adds the tensors of every file of checkpoint folder `dir` (networks, Adam, DAgger buffer) and
/// its counters, normaliser and RNG position (not its timing) to `out`.
fn add_checkpoint(out: &mut BTreeMap<String, String>, key: &str, dir: &Path) {
    for f in [
        "model.safetensors",
        "dagger.safetensors",
        "warm_start_dagger.safetensors",
    ] {
        if dir.join(f).exists() {
            out.insert(format!("{key}/{f}"), format!("{:?}", tensors(&dir.join(f))));
        }
    }
    let mut st: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("state.json")).unwrap()).unwrap();
    st.as_object_mut().unwrap().remove("wall_s");
    out.insert(format!("{key}/state.json"), st.to_string());
}

/// Everything a run computed, without timings: each stage's result and final checkpoint, and the
/// published policy.
fn fingerprint(root: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let m = Manifest::load(root).unwrap().unwrap();
    assert!(m.finished);
    let geometry = stage_dir(root, "001-geometry");
    for f in ["encoder.safetensors", "z.safetensors"] {
        out.insert(
            format!("001-geometry/{f}"),
            format!("{:?}", tensors(&geometry.join(f))),
        );
    }
    for s in &m.stages {
        let mut rec = serde_json::to_value(s).unwrap();
        rec.as_object_mut().unwrap().remove("wall_s");
        out.insert(format!("{}/result", s.name), rec.to_string());
        let iterations = match &s.result {
            StageResult::Ppo(r) => r.iterations,
            StageResult::Distill(r) => r.iterations,
            _ => continue,
        };
        let run = RunDir::new(&stage_dir(root, &s.name));
        add_checkpoint(&mut out, &s.name, &run.checkpoint_path(iterations));
        if let StageResult::Ppo(r) = &s.result {
            if let Some(best) = r.selected {
                let key = format!("{}/best", s.name);
                add_checkpoint(&mut out, &key, &run.best_path(best.iteration));
            }
        }
    }
    let published = RunDir::new(root).latest().unwrap().unwrap();
    add_checkpoint(&mut out, "published", &published);
    out
}

/// Every tensor, result and state of run `b` equals run `a`'s ([`fingerprint`]).
fn assert_same_tensors(a: &Path, b: &Path) {
    let (a, b) = (fingerprint(a), fingerprint(b));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (k, v) in &a {
        assert_eq!(v, &b[k], "{k} differs");
    }
}

fn stage_dir(root: &Path, name: &str) -> PathBuf {
    root.join("stages").join(name)
}

fn ppo(m: &Manifest, name: &str) -> unidex_trainer::pipeline::PpoResult {
    match &m
        .get(name)
        .unwrap_or_else(|| panic!("{name} not done"))
        .result
    {
        StageResult::Ppo(r) => r.clone(),
        other => panic!("{name}: {other:?}"),
    }
}

fn tasks_of(root: &Path, name: &str) -> Vec<usize> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(stage_dir(root, name).join("tasks.json")).unwrap())
            .unwrap();
    serde_json::from_value(v["tasks"].clone()).unwrap()
}

fn norm_count(checkpoint: &Path) -> f64 {
    let st: serde_json::Value =
        serde_json::from_slice(&std::fs::read(checkpoint.join("state.json")).unwrap()).unwrap();
    st["norm"]["count"].as_f64().unwrap()
}

/// The Adam step count stored in a checkpoint's `model.safetensors` metadata.
fn adam_step(checkpoint: &Path) -> u64 {
    let bytes = std::fs::read(checkpoint.join("model.safetensors")).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let adam: serde_json::Value =
        serde_json::from_str(&meta.metadata().as_ref().unwrap()["adam"]).unwrap();
    adam["step"].as_u64().unwrap()
}

#[test]
fn the_tiny_pipeline_runs_every_stage() {
    let root = reference();
    let cfg = tiny();
    let p = cfg.pipeline.clone().unwrap();
    let m = Manifest::load(root).unwrap().unwrap();
    let names: Vec<&str> = m.stages.iter().map(|s| s.name.as_str()).collect();
    let want = [
        "001-geometry",
        "002-clustering",
        "003-curriculum",
        "004-level-0",
        "005-level-1",
        "006-eval-sg1",
        "007-gigsl1-specialist-00",
        "008-gigsl1-specialist-01",
        "009-gigsl1-distill",
        "010-eval-sg2",
        "011-gigsl2-specialist-00",
        "012-gigsl2-specialist-01",
        "013-gigsl2-distill",
        "014-eval-sg3",
    ];
    let mut sorted = names.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, want, "stages done");
    assert!(m.finished);
    for n in want {
        assert!(stage_dir(root, n).join("result.json").exists(), "{n}");
    }

    // Geometry and clustering: every task's online assignment is its nearest centre.
    let n_tasks = match m.get("001-geometry").unwrap().result {
        StageResult::Geometry { tasks, .. } => tasks,
        ref r => panic!("{r:?}"),
    };
    assert_eq!(n_tasks, 8);
    let z = {
        let bytes = std::fs::read(stage_dir(root, "001-geometry").join("z.safetensors")).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let v = st.tensor("z").unwrap();
        assert_eq!(v.shape(), [n_tasks, GEOMETRY_DIM]);
        v.data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect::<Vec<f32>>()
    };
    let clustering =
        Clustering::load(&stage_dir(root, "002-clustering").join("clusters.json")).unwrap();
    assert_eq!(clustering.n_clusters(), 2);
    let nearest: Vec<usize> = z
        .chunks_exact(GEOMETRY_DIM)
        .map(|x| clustering.assign(x).unwrap())
        .collect();

    // The curriculum: 1 task, then all 8; level 1 starts from level 0's weights; each level ends
    // exactly where its saturation rule (or budget) says, given its recorded success.
    let rule = LevelRule {
        min_iterations: p.level_min_iterations,
        window: p.level_window,
        threshold: p.level_saturation,
        floor: p.level_success_floor,
    };
    assert_eq!(tasks_of(root, "004-level-0").len(), 1);
    assert_eq!(tasks_of(root, "005-level-1"), (0..8).collect::<Vec<_>>());
    for name in ["004-level-0", "005-level-1"] {
        let r = ppo(&m, name);
        let success: Vec<Option<f64>> = RunDir::new(&stage_dir(root, name))
            .read_metrics()
            .unwrap()
            .iter()
            .map(|v| v["success_rate"].as_f64())
            .collect();
        assert_eq!(success.len(), r.iterations);
        let first = (1..=p.level_iterations)
            .find(|&k| k <= success.len() && rule.saturated(&success[..k]))
            .unwrap_or(p.level_iterations);
        assert_eq!(r.iterations, first, "{name}");
        assert_eq!(r.saturated, first < p.level_iterations, "{name}");
    }
    let ckpt = |name: &str, it: usize| RunDir::new(&stage_dir(root, name)).checkpoint_path(it);
    let per_iteration = (cfg.ppo.num_envs * cfg.ppo.rollout_steps) as f64;
    let (l0, l1) = (ppo(&m, "004-level-0"), ppo(&m, "005-level-1"));
    // Snapshot selection (`train.select_every`): every PPO stage validated its mean action and
    // hands on its best snapshot, Adam included. No tiny stage ever succeeds, so each tie goes to
    // the later snapshot: the last one, validated also where the saturation rule ended a level.
    let handed = |name: &str| {
        let r = ppo(&m, name);
        let s = r
            .selected
            .unwrap_or_else(|| panic!("{name} selected no snapshot"));
        assert_eq!(
            (s.iteration, s.validation_success),
            (r.iterations, 0.0),
            "{name}"
        );
        let dir = RunDir::new(&stage_dir(root, name)).best_path(s.iteration);
        assert!(dir.join("validation.json").exists(), "{name}");
        assert_eq!(
            adam_step(&dir),
            adam_step(&ckpt(name, r.iterations)),
            "{name}"
        );
        dir
    };
    // The normaliser continues across warm starts: counts add up.
    let base = norm_count(&handed("004-level-0"));
    assert_eq!(
        norm_count(&ckpt("005-level-1", l1.iterations)),
        base + per_iteration * l1.iterations as f64
    );

    // `level_carry_optimizer`: level 1 continues level 0's Adam (its step count adds up); a
    // specialist starts a fresh one.
    assert!(
        p.level_carry_optimizer,
        "tiny-pipeline.toml carries the optimiser"
    );
    let steps_per_iteration = (cfg.ppo.epochs * cfg.ppo.minibatches) as u64;
    assert_eq!(
        adam_step(&ckpt("005-level-1", l1.iterations)),
        adam_step(&handed("004-level-0")) + steps_per_iteration * l1.iterations as u64
    );

    // Specialists: each fine-tunes SG_i on exactly the tasks nearest to its centre.
    for (i, sg) in [
        (1, handed("005-level-1")),
        (2, ckpt("009-gigsl1-distill", p.distill_iterations)),
    ] {
        let first = if i == 1 { 7 } else { 11 };
        for j in 0..2 {
            let name = format!("{:03}-gigsl{i}-specialist-{j:02}", first + j);
            let want: Vec<usize> = (0..8).filter(|&t| nearest[t] == j).collect();
            assert!(!want.is_empty());
            assert_eq!(tasks_of(root, &name), want, "{name}");
            let r = ppo(&m, &name);
            assert_eq!(r.iterations, p.specialist_iterations);
            handed(&name);
            assert_eq!(
                norm_count(&ckpt(&name, r.iterations)),
                norm_count(&sg) + per_iteration * r.iterations as f64,
                "{name} does not start from SG_{i}"
            );
            assert_eq!(
                adam_step(&ckpt(&name, r.iterations)),
                steps_per_iteration * r.iterations as u64,
                "{name} starts a fresh Adam"
            );
        }
    }

    // Distillation: the student starts from SG_i and ends with a wrapped 64-sample DAgger buffer.
    for (name, sg) in [
        ("009-gigsl1-distill", handed("005-level-1")),
        (
            "013-gigsl2-distill",
            ckpt("009-gigsl1-distill", p.distill_iterations),
        ),
    ] {
        let end = ckpt(name, p.distill_iterations);
        assert_eq!(
            norm_count(&end),
            norm_count(&sg) + (cfg.ppo.num_envs * p.distill_iterations) as f64,
            "{name}"
        );
        let buf = tensors(&end.join("dagger.safetensors"));
        assert_eq!(buf.len(), 3, "{buf:?}");
        // The distillation's minibatches are its own, not the PPO levels'.
        let stage_cfg = RunDir::new(&end.join("../..")).load_config().unwrap();
        assert_eq!(stage_cfg.ppo.minibatches, p.distill_minibatches, "{name}");
        assert_ne!(p.distill_minibatches, cfg.ppo.minibatches);
        match &m.get(name).unwrap().result {
            StageResult::Distill(d) => {
                assert_eq!((d.teachers, d.iterations), (2, p.distill_iterations));
                assert!(d.action_loss.is_finite() && d.value_loss.is_finite());
            }
            r => panic!("{r:?}"),
        }
    }

    // The published policy is SG_3, the last distillation's student.
    let published = RunDir::new(root).latest().unwrap().unwrap();
    let model = |d: &Path| {
        let mut t = tensors(&d.join("model.safetensors"));
        t.retain(|k, _| k.starts_with("model."));
        t
    };
    assert_eq!(
        model(&published),
        model(&ckpt("013-gigsl2-distill", p.distill_iterations))
    );
    let (_, _, state) = RunDir::new(root).load_policy().unwrap();
    let total =
        l0.iterations + l1.iterations + 4 * p.specialist_iterations + 2 * p.distill_iterations;
    assert_eq!(state.iteration, total);
    let md = std::fs::read_to_string(root.join("eval.md")).unwrap();
    for s in [
        "| train |",
        "unseen objects (seen categories)",
        "| unseen categories |",
        "| SG_1 |",
        "| SG_2 |",
        "**SG_3 (final)**",
    ] {
        assert!(md.contains(s), "{s} missing from\n{md}");
    }
}

#[test]
fn a_pipeline_stopped_inside_gigsl_resumes_to_the_same_tensors() {
    let root = scratch("stopped");
    let cfg = tiny();
    // Stopped inside the autoencoder's fit, after 2 of its 3 epochs.
    let s = run_pipeline(&cfg, &root, &opts(false, Some(("geometry", 2))), &mut Quiet).unwrap();
    assert!(!s.finished && s.ran.is_empty());
    let geometry = stage_dir(&root, "001-geometry");
    assert!(geometry.join("checkpoints/epoch-000002").exists());
    assert!(!geometry.join("encoder.safetensors").exists());
    // A fresh start in the same folder is refused.
    let e = run_pipeline(&cfg, &root, &opts(false, None), &mut Quiet).unwrap_err();
    assert!(e.to_string().contains("--resume"), "{e}");

    // Resumed, then stopped mid-distillation, after its checkpoint at 16 of 32 DAgger iterations
    // (4 more lost).
    let s = run_pipeline(
        &cfg,
        &root,
        &opts(true, Some(("gigsl1-distill", 20))),
        &mut Quiet,
    )
    .unwrap();
    assert!(!s.finished);
    let m = Manifest::load(&root).unwrap().unwrap();
    assert!(m.get("008-gigsl1-specialist-01").is_some());
    assert!(m.get("009-gigsl1-distill").is_none());
    let distill = RunDir::new(&stage_dir(&root, "009-gigsl1-distill"));
    assert_eq!(distill.checkpoint_iterations().unwrap(), vec![16]);
    assert_eq!(distill.read_metrics().unwrap().len(), 20);

    // Resumed on one worker thread, stopped again mid-specialist of the second cycle (after its
    // checkpoint at 2 of 4 iterations).
    let mut one = cfg.clone();
    one.threads = 1;
    one.pipeline.as_mut().unwrap().workers = 1;
    let s = run_pipeline(
        &one,
        &root,
        &opts(true, Some(("gigsl2-specialist-01", 3))),
        &mut Quiet,
    )
    .unwrap();
    assert!(!s.finished);
    assert!(
        s.ran.contains(&"009-gigsl1-distill".to_string()),
        "{:?}",
        s.ran
    );
    let m = Manifest::load(&root).unwrap().unwrap();
    assert!(m.get("012-gigsl2-specialist-01").is_none());

    // Resumed to the end: every tensor of every stage equals the uninterrupted run's.
    let s = run_pipeline(&cfg, &root, &opts(true, None), &mut Quiet).unwrap();
    assert!(s.finished);
    assert_same_tensors(reference(), &root);
}

/// `unidex train --fork`: a run forked from the reference at its first distillation copies the
/// eight stages before it; with the same config it ends with every tensor equal to the
/// reference's, with raw distillation labels it keeps the copied stages' tensors and records
/// which field differs; a fork with one more GiGSL cycle copies every stage and runs the cycle.
/// Forks into a used folder, at a stage that neither the source finished nor follows its stages,
/// or with a config whose stages differ are refused, and leave nothing behind.
#[test]
fn a_forked_pipeline_copies_the_stages_before_its_fork_and_runs_the_rest() {
    let src = reference();
    let cfg = tiny();
    let same = scratch("fork-same");
    let rec = fork_pipeline(&cfg, &same, src, "gigsl1-distill").unwrap();
    assert_eq!(rec.first_difference, None);
    assert_eq!(rec.stages.len(), 8);
    assert_eq!(rec.stages[7], "008-gigsl1-specialist-01");
    let s = run_pipeline(&cfg, &same, &opts(true, None), &mut Quiet).unwrap();
    assert!(s.finished);
    assert_eq!(s.ran[0], "009-gigsl1-distill", "{:?}", s.ran);
    assert!(!s.ran.iter().any(|r| rec.stages.contains(r)), "{:?}", s.ran);
    assert_same_tensors(src, &same);
    assert_eq!(
        Manifest::load(&same).unwrap().unwrap().forked_from,
        Some(rec)
    );

    let mut raw = cfg.clone();
    raw.pipeline.as_mut().unwrap().distill_labels = DistillLabels::Raw;
    let dir = scratch("fork-raw");
    let rec = fork_pipeline(&raw, &dir, src, "009-gigsl1-distill").unwrap();
    assert_eq!(
        rec.first_difference.as_deref(),
        Some("pipeline.distill_labels")
    );
    assert!(
        run_pipeline(&raw, &dir, &opts(true, None), &mut Quiet)
            .unwrap()
            .finished
    );
    let (a, b) = (fingerprint(src), fingerprint(&dir));
    for (k, v) in &a {
        if rec.stages.iter().any(|s| k.starts_with(s.as_str())) {
            assert_eq!(v, &b[k], "{k} differs from the source");
        }
    }
    assert_eq!(RunDir::new(&dir).load_config().unwrap(), raw);

    // A finished run continued by one more GiGSL cycle: every stage copied, four run.
    let mut longer = cfg.clone();
    longer.pipeline.as_mut().unwrap().gigsl_iterations = 3;
    let more = scratch("fork-more");
    let rec = fork_pipeline(&longer, &more, src, "gigsl3-specialist-00").unwrap();
    assert_eq!(rec.stages.len(), 14);
    assert_eq!(
        rec.first_difference.as_deref(),
        Some("pipeline.gigsl_iterations")
    );
    let mut s = run_pipeline(&longer, &more, &opts(true, None), &mut Quiet).unwrap();
    assert!(s.finished);
    s.ran.sort(); // the two specialists finish in either order
    assert_eq!(
        s.ran,
        [
            "015-gigsl3-specialist-00",
            "016-gigsl3-specialist-01",
            "017-gigsl3-distill",
            "018-eval-sg4"
        ]
    );

    // Refusals.
    let e = fork_pipeline(&cfg, &same, src, "gigsl1-distill").unwrap_err();
    assert!(e.to_string().contains("already exists"), "{e}");
    let e = fork_pipeline(&cfg, &scratch("fork-bad"), src, "gigsl9-distill").unwrap_err();
    assert!(
        e.to_string().contains("gigsl9-distill") && e.to_string().contains("001-geometry"),
        "{e}"
    );
    let mut short = cfg.clone();
    short.pipeline.as_mut().unwrap().gigsl_iterations = 1;
    let bad = scratch("fork-short");
    let e = fork_pipeline(&short, &bad, src, "gigsl2-specialist-00").unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("011-gigsl2-specialist-00") && text.contains("pipeline.gigsl_iterations"),
        "{text}"
    );
    assert!(!bad.exists());
    let parent = bad.parent().unwrap();
    let left: Vec<_> = std::fs::read_dir(parent)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("fork-tmp"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn the_learning_curves_follow_the_stages_env_steps() {
    let root = reference();
    let m = Manifest::load(root).unwrap().unwrap();
    let c = pipeline_curve(root).unwrap();
    // One generalist point per evaluation, at the env steps of every PPO and DAgger stage before it.
    let mut steps = 0u64;
    let mut expected = Vec::new();
    for s in &m.stages {
        match &s.result {
            StageResult::Ppo(r) => steps += r.env_steps,
            StageResult::Distill(r) => steps += r.env_steps,
            StageResult::Eval { splits } => {
                expected.push((steps as f64, 100.0 * splits[0].success_rate));
            }
            _ => {}
        }
    }
    assert_eq!(c.generalists, expected);
    assert_eq!(c.generalists.len(), 3);
    // Rollout points: the levels' and distillations' episode ends, in order, none past the end.
    assert!(c.rollouts.windows(2).all(|w| w[0].0 <= w[1].0));
    assert!(c
        .rollouts
        .iter()
        .all(|p| p.0 <= steps as f64 && (0.0..=100.0).contains(&p.1)));
    let png = scratch("curves").with_extension("png");
    plot_pipeline_curves(&png, &[("tiny".into(), root.to_path_buf())]).unwrap();
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // Not a pipeline run: the error names the manifest.
    let e = pipeline_curve(&scratch("not-a-run"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("pipeline.json"), "{e}");
}

/// The tiny pipeline with `learner = "dagger"`: levels and specialists imitate the scripted grasp.
fn tiny_dagger() -> TrainConfig {
    let mut cfg = tiny();
    let w = &mut cfg.warm_start;
    w.teacher = WarmTeacher::Scripted;
    w.beta_rounds = 2;
    w.buffer_rounds = 2;
    w.epochs = 1;
    w.minibatch = 32;
    w.ppo_std = 0.05;
    cfg.pipeline.as_mut().unwrap().learner = Learner::Dagger;
    cfg
}

#[test]
fn a_dagger_learner_pipeline_trains_its_stages_by_dagger_and_resumes_to_the_same_tensors() {
    let cfg = tiny_dagger();
    let whole = scratch("dagger-whole");
    assert!(
        run_pipeline(&cfg, &whole, &opts(false, None), &mut Quiet)
            .unwrap()
            .finished
    );
    // Levels and specialists ran DAgger rounds (one metrics line per 2-iteration episode), their
    // checkpoints hold the aggregated dataset, and σ is the warm start's ppo_std.
    let m = Manifest::load(&whole).unwrap().unwrap();
    for name in ["004-level-0", "005-level-1", "008-gigsl1-specialist-01"] {
        let r = ppo(&m, name);
        let run = RunDir::new(&stage_dir(&whole, name));
        let lines = run.read_metrics().unwrap();
        assert_eq!(lines.len(), r.iterations / 2, "{name}");
        assert!(lines.iter().all(|l| l["phase"] == "warm_start"), "{name}");
        let last = run.checkpoint_path(r.iterations);
        assert!(
            last.join("warm_start_dagger.safetensors").exists(),
            "{name}"
        );
        let (_, ac, _) = run.load_policy().unwrap();
        let ls = 0.05f32.ln();
        assert!(
            ac.log_std.value.as_slice().iter().all(|&v| v == ls),
            "{name}"
        );
    }
    // Every level starts with the teacher executing every episode (β = 1), so the first line of a
    // level counts no student episode.
    let first = RunDir::new(&stage_dir(&whole, "005-level-1"))
        .read_metrics()
        .unwrap();
    assert!(first[0]["success_rate"].is_null() && first[0]["beta"] == 1.0);

    // Stopped inside level 1 after its first round, then inside a second-cycle specialist, and
    // resumed: every tensor (datasets included) equals the uninterrupted run's.
    let root = scratch("dagger-stopped");
    let s = run_pipeline(&cfg, &root, &opts(false, Some(("level-1", 2))), &mut Quiet).unwrap();
    assert!(!s.finished);
    let level = RunDir::new(&stage_dir(&root, "005-level-1"));
    assert_eq!(level.checkpoint_iterations().unwrap(), vec![2]);
    let s = run_pipeline(
        &cfg,
        &root,
        &opts(true, Some(("gigsl2-specialist-00", 2))),
        &mut Quiet,
    )
    .unwrap();
    assert!(!s.finished);
    let s = run_pipeline(&cfg, &root, &opts(true, None), &mut Quiet).unwrap();
    assert!(s.finished);
    assert_same_tensors(&whole, &root);
}

#[test]
fn a_resumed_pipeline_refuses_another_config() {
    let root = scratch("refuse");
    let cfg = tiny();
    // Stop before the clustering: only the geometry stage ran.
    let s = run_pipeline(
        &cfg,
        &root,
        &opts(false, Some(("clustering", 0))),
        &mut Quiet,
    )
    .unwrap();
    assert_eq!(s.ran, vec!["001-geometry".to_string()]);
    let mut other = cfg.clone();
    other.pipeline.as_mut().unwrap().n_clusters = 3;
    let e = run_pipeline(&other, &root, &opts(true, None), &mut Quiet)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pipeline.json") && e.contains("pipeline.n_clusters"),
        "{e}"
    );
    // Threads and the worker pool may change (results do not depend on them).
    let mut spread = cfg.clone();
    spread.threads = 1;
    spread.pipeline.as_mut().unwrap().workers = 5;
    let s = run_pipeline(
        &spread,
        &root,
        &opts(true, Some(("curriculum", 0))),
        &mut Quiet,
    )
    .unwrap();
    assert_eq!(s.ran, vec!["002-clustering".to_string()]);
    // A manifest written for another config is refused even when config.toml matches.
    let mut m = Manifest::load(&root).unwrap().unwrap();
    m.config_sha256 = "0".repeat(64);
    m.save(&root).unwrap();
    let e = run_pipeline(&cfg, &root, &opts(true, None), &mut Quiet)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pipeline.json") && e.contains("different config"),
        "{e}"
    );
}

#[test]
fn the_full_size_config_is_valid_and_has_the_paper_task_counts() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/unidexgrasp-state.toml");
    let cfg = TrainConfig::from_toml_file(&path).unwrap();
    let p = cfg.pipeline.as_ref().unwrap();
    assert_eq!((p.n_clusters, p.dagger_buffer), (20, 2000));
    assert_eq!(p.curriculum_sizes, vec![1, 300, 900]);
    // N_train = 3,200 tasks: the level sizes fit, and every cluster can be non-empty.
    assert_eq!(cfg.tasks.max_objects * cfg.tasks.rotations, 3200);
    let lib = ObjectLibrary::generate(&LibraryConfig {
        seed: cfg.tasks.library_seed,
        instances_per_category: cfg.tasks.instances_per_category,
        ..Default::default()
    })
    .unwrap();
    let train = lib.split(Split::Train).count();
    assert!(train >= cfg.tasks.max_objects, "{train} training objects");
}

#[test]
fn the_ablation_config_is_valid_and_its_variants_differ_only_in_the_curriculum() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/ablation-mid.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let cfg = TrainConfig::from_toml_str(&text, "ablation-mid.toml").unwrap();
    let p = cfg.pipeline.as_ref().unwrap();
    assert_eq!(p.learner, Learner::Dagger);
    assert_eq!(cfg.warm_start.teacher, WarmTeacher::Scripted);
    // 12 categories × 10 objects × 4 poses; the levels fit below the 480 tasks.
    assert_eq!(cfg.tasks.categories.len(), 12);
    assert_eq!(cfg.tasks.max_objects * cfg.tasks.rotations, 480);
    assert!(p.curriculum_sizes.last().unwrap() < &480);
    // A level may saturate only after its β ramp and a whole window of the student alone.
    let e = cfg.iterations_per_episode();
    assert!(p.level_min_iterations >= cfg.warm_start.beta_rounds * e + p.level_window);
    // scripts/ablation.sh makes the OCL and no-curriculum variants by these two replacements.
    for variant in ["ocl", "none"] {
        let v = text
            .replace(
                "curriculum = \"geo\"",
                &format!("curriculum = \"{variant}\""),
            )
            .replace("gigsl_iterations = 2", "gigsl_iterations = 0");
        let c = TrainConfig::from_toml_str(&v, "variant.toml").unwrap();
        let q = c.pipeline.as_ref().unwrap();
        assert_eq!(format!("{:?}", q.curriculum).to_lowercase(), variant);
        assert_eq!(q.gigsl_iterations, 0);
    }
}

/// The PPO ablation (scripts/ablation-ppo.sh): the base config is valid, learns with PPO, and the
/// script's replacements give OCL and no-curriculum variants with the same total cap on env steps
/// and no GiGSL; the GeoCurriculum run has one GiGSL cycle whose distillations use their own
/// minibatches; every split is evaluated on >= 500 episodes.
#[test]
fn the_ppo_ablation_configs_share_one_budget_and_differ_in_the_curriculum() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/ablation-ppo-box.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let cfg = TrainConfig::from_toml_str(&text, "ablation-ppo-box.toml").unwrap();
    let p = cfg.pipeline.as_ref().unwrap();
    assert_eq!(p.learner, Learner::Ppo);
    assert_eq!((p.gigsl_iterations, p.n_clusters), (1, 4));
    assert!(p.distill_minibatches > cfg.ppo.minibatches);
    let tasks = cfg.tasks.max_objects * cfg.tasks.rotations;
    assert_eq!(tasks, 80);
    assert!(tasks * cfg.tasks.eval_repeats >= 500);
    let levels = p.curriculum_sizes.len() + 1;
    let cap = levels * p.level_iterations;
    for (variant, n_levels, per_level) in [("ocl", 3, "6500"), ("none", 1, "19500")] {
        let v = text
            .replace(
                "curriculum = \"geo\"",
                &format!("curriculum = \"{variant}\""),
            )
            .replace(
                "level_iterations = 4875 ",
                &format!("level_iterations = {per_level} "),
            )
            .replace("gigsl_iterations = 1 ", "gigsl_iterations = 0 ");
        let c = TrainConfig::from_toml_str(&v, "variant.toml").unwrap();
        let q = c.pipeline.as_ref().unwrap();
        assert_eq!(format!("{:?}", q.curriculum).to_lowercase(), variant);
        assert_eq!(q.gigsl_iterations, 0);
        assert_eq!(n_levels * q.level_iterations, cap, "{variant}");
    }
}
