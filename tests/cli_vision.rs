//! `unidex vision` end to end on the smoke configs: a tiny state teacher, the vision student
//! distilled from it, and the evaluation rows of both; the run is bit-reproducible.

use std::path::{Path, PathBuf};

mod common;
use common::{
    assert_same_files, assert_teacher_rows_are_its_own, kill_when_exists, run_ok, tensors,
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
            "teacher_config = \"assets/configs/tiny.toml\"",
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

/// `tiny-vision.toml` with its teacher set to `teacher` and `extra` (TOML sections) appended,
/// written as `dir/name`.
fn vision_config_plus(dir: &Path, teacher: &Path, name: &str, extra: &str) -> PathBuf {
    let cfg = dir.join(name);
    let text = std::fs::read_to_string(vision_config(dir, teacher)).unwrap() + extra;
    std::fs::write(&cfg, text).unwrap();
    cfg
}

/// A `[finetune]` section of `iterations` tiny PPO iterations (4 envs, one-step critic warm-up).
fn finetune_section(iterations: usize) -> String {
    format!(
        "\n[finetune]\niterations = {iterations}\ncritic_warmup = 1\n\n[finetune.ppo]\n\
         num_envs = 4\nrollout_steps = 8\nminibatches = 2\nepochs = 2\n"
    )
}

/// Trains `assets/configs/tiny-pipeline.toml` (a pipeline with GeoClusters) into `dir/pipeline`.
fn tiny_pipeline_teacher(dir: &Path) -> PathBuf {
    let teacher = dir.join("pipeline");
    run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(config("tiny-pipeline.toml"))
            .arg("--out")
            .arg(&teacher),
    );
    teacher
}

/// `unidex vision --config cfg --out out`, which must succeed; returns `out`.
fn run_vision(cfg: &Path, out: &Path) -> PathBuf {
    run_ok(
        unidex()
            .args(["vision", "--config"])
            .arg(cfg)
            .arg("--out")
            .arg(out),
    );
    out.to_path_buf()
}

#[test]
fn vision_distillation_writes_both_evaluations_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    let cfg = vision_config(dir.path(), &teacher);
    let (a, b) = (
        run_vision(&cfg, &dir.path().join("a")),
        run_vision(&cfg, &dir.path().join("b")),
    );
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
    for name in [
        "tiny-vision.toml",
        "vision-ppo-box.toml",
        "vision-quick.toml",
    ] {
        let cfg = unidex_trainer::vision::VisionRunConfig::from_toml_file(&config(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(cfg.updates > 0, "{name}");
    }
}

/// `[finetune]`: PPO on the distilled student with the backbone frozen — every backbone tensor of
/// the fine-tuned student equals the distilled one's bit for bit, the policy MLP and the critic
/// head moved, the `finetuned` rows are evaluated on the same episodes, and the run replays.
#[test]
fn the_finetuning_keeps_the_backbone_frozen_and_is_evaluated() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    let cfg = vision_config_plus(dir.path(), &teacher, "ft.toml", &finetune_section(3));
    let (a, b) = (
        run_vision(&cfg, &dir.path().join("a")),
        run_vision(&cfg, &dir.path().join("b")),
    );
    let distilled = tensors(&a.join("student.safetensors"));
    let tuned = tensors(&a.join("finetune/student.safetensors"));
    let (mut frozen, mut moved) = (0, 0);
    for (name, data) in &distilled {
        if !name.starts_with("model.") {
            continue;
        }
        let t = &tuned[name];
        if name.starts_with("model.backbone.") {
            assert_eq!(t, data, "{name} changed in the fine-tuning");
            frozen += 1;
        } else if name.starts_with("model.policy.") && t != data {
            moved += 1;
        }
    }
    assert!(frozen > 10 && moved > 0, "{frozen} frozen, {moved} moved");
    let critic = tensors(&a.join("critic.safetensors"));
    let tuned_critic = tensors(&a.join("finetune/critic.safetensors"));
    assert!(critic
        .iter()
        .any(|(n, d)| n.starts_with("model.critic.") && tuned_critic[n] != *d));
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("eval.json")).unwrap()).unwrap();
    let (rows, base) = (
        eval["finetuned"].as_array().unwrap(),
        eval["student"].as_array().unwrap(),
    );
    assert_eq!(rows.len(), 3);
    for (r, s) in rows.iter().zip(base) {
        assert_eq!(r["episodes"], s["episodes"], "{eval}");
    }
    let metrics = std::fs::read_to_string(a.join("finetune/metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 3);
    assert_same_files(
        &a,
        &b,
        &[
            "eval.json",
            "finetune/student.safetensors",
            "finetune/critic.safetensors",
            "finetune/metrics.jsonl",
        ],
        "two runs",
    );
}

/// Messages per topic of a recorded episode (read with the `mcap` crate).
fn topics(path: &Path) -> std::collections::BTreeMap<String, usize> {
    let bytes = std::fs::read(path).unwrap();
    let mut n = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *n.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    n
}

/// A finished vision run is a policy like a state run's: `unidex eval --run R` evaluates every
/// student it holds again beside its teacher (Table 1's layout; the same rows as the run's own
/// `eval.md` on the same episodes, more episodes with `--rotations`), and `unidex rollout --policy
/// R` runs its best student on R_t and the rendered cloud, recording the cloud of every step; the
/// episode replays bit-exactly and a second rollout writes the same bytes.
#[test]
fn a_vision_run_is_evaluated_and_rolled_out_like_a_state_run() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_teacher(dir.path());
    let cfg = vision_config_plus(dir.path(), &teacher, "ft.toml", &finetune_section(2));
    let run = run_vision(&cfg, &dir.path().join("v"));
    let out = run_ok(unidex().args(["eval", "--run"]).arg(&run));
    let md = std::fs::read_to_string(run.join("eval.md")).unwrap();
    let table = out.split_once('\n').unwrap().1;
    assert_eq!(table, md, "a re-evaluation gives the run's own rows");
    for row in [
        "| state teacher |",
        "| VG_1 (vision) |",
        "| VG_1 fine-tuned |",
    ] {
        assert!(table.contains(row), "{row} missing:\n{table}");
    }
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("eval.json")).unwrap()).unwrap();
    let episodes = eval["student"][0]["episodes"].as_u64().unwrap();
    let more = run_ok(
        unidex()
            .args(["eval", "--rotations", "3", "--run"])
            .arg(&run),
    );
    assert!(
        more.contains(&format!("(0/{})", 3 * episodes))
            || more.contains(&format!("/{}) |", 3 * episodes)),
        "3 drop poses per object: {more}"
    );
    let refused = unidex()
        .args(["eval", "--checkpoint", "x", "--run"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("vision run"));

    let rollout = |name: &str| -> (PathBuf, String) {
        let rec = dir.path().join(name);
        let o = unidex()
            .args([
                "rollout",
                "--episodes",
                "1",
                "--categories",
                "box",
                "--policy",
            ])
            .arg(&run)
            .arg("--record")
            .arg(&rec)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (rec, String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (rec, said) = rollout("a.mcap");
    assert!(said.contains("the vision student VG_1"), "{said}");
    let n = topics(&rec);
    let steps = run_ok(unidex().arg("replay").arg(&rec));
    assert!(steps.contains("replayed bit-exactly"), "{steps}");
    let steps: usize = steps
        .split_whitespace()
        .nth(1)
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("{steps}"));
    assert_eq!(n["/unidex/points"], steps + 1, "a cloud per state: {n:?}");
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        std::fs::read(rollout("b.mcap").0).unwrap()
    );
    // The rollout runs the student with the best training success in eval.json.
    let mut e = eval.clone();
    e["finetuned"][0]["success_rate"] = serde_json::json!(0.5);
    std::fs::write(run.join("eval.json"), serde_json::to_vec(&e).unwrap()).unwrap();
    assert!(rollout("c.mcap")
        .1
        .contains("the vision student VG_1 fine-tuned"));
}

/// `[gigsl]` on a pipeline teacher (tiny-pipeline.toml): one specialist per GeoCluster of the
/// teacher, fine-tuned with the backbone frozen, then VG_2 distilled from them and evaluated on the
/// same episodes; the run replays bit-exactly. A teacher without GeoClusters is refused by name.
#[test]
fn vision_gigsl_fine_tunes_a_specialist_per_cluster_and_distils_vg2() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_pipeline_teacher(dir.path());
    let gigsl = "\n[gigsl]\ncycles = 1\ndistill_updates = 4\n\n[gigsl.specialist]\niterations = 2\n\n\
                 [gigsl.specialist.ppo]\nnum_envs = 4\nrollout_steps = 8\nminibatches = 2\nepochs = 2\n";
    let cfg = vision_config_plus(dir.path(), &teacher, "gigsl.toml", gigsl);
    let (a, b) = (
        run_vision(&cfg, &dir.path().join("a")),
        run_vision(&cfg, &dir.path().join("b")),
    );
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("eval.json")).unwrap()).unwrap();
    let g = eval["gigsl"].as_array().unwrap();
    assert_eq!(g.len(), 1, "{eval}");
    assert_eq!(g[0]["name"], "VG_2");
    let (rows, base) = (
        g[0]["splits"].as_array().unwrap(),
        eval["student"].as_array().unwrap(),
    );
    assert_eq!(rows.len(), 3);
    for (r, s) in rows.iter().zip(base) {
        assert_eq!(r["episodes"], s["episodes"], "{eval}");
    }
    let vg1 = tensors(&a.join("student.safetensors"));
    for c in ["00", "01"] {
        let s = tensors(&a.join(format!("gigsl/cycle-1/specialist-{c}/student.safetensors")));
        for (name, data) in vg1.iter().filter(|(n, _)| n.starts_with("model.backbone.")) {
            assert_eq!(&s[name], data, "specialist {c}: {name} moved");
        }
    }
    // `unidex eval` finds VG_2 in the run folder and gives its rows again.
    let out = run_ok(unidex().args(["eval", "--run"]).arg(&a));
    assert!(out.contains("| VG_2 |"), "{out}");
    assert_eq!(
        out.split_once('\n').unwrap().1,
        std::fs::read_to_string(a.join("eval.md")).unwrap()
    );
    let vg2 = tensors(&a.join("gigsl/cycle-1/generalist/student.safetensors"));
    assert!(vg1
        .iter()
        .any(|(n, d)| n.starts_with("model.backbone.") && vg2[n] != *d));
    assert_same_files(
        &a,
        &b,
        &[
            "eval.json",
            "gigsl/cycle-1/specialist-00/student.safetensors",
            "gigsl/cycle-1/specialist-01/critic.safetensors",
            "gigsl/cycle-1/generalist/student.safetensors",
            "gigsl/cycle-1/generalist/metrics.jsonl",
        ],
        "two runs",
    );
    // A plain run as the teacher has no GeoClusters.
    let plain = tiny_teacher(dir.path());
    let cfg = vision_config_plus(dir.path(), &plain, "gigsl-plain.toml", gigsl);
    let refused = unidex()
        .args(["vision", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.path().join("plain"))
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("clustering") && err.contains("teacher"),
        "{err}"
    );
}

/// The README's vision smoke job: `unidex train` on tiny-vision.toml trains its teacher into
/// `R/teacher` and writes `R/eval.json` with the vision student's rows beside the teacher's; run
/// again with `--resume` it finds the finished run.
#[test]
fn unidex_train_on_tiny_vision_trains_the_teacher_and_the_student() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = dir.path().join("tiny-vision");
    run_ok(
        unidex()
            .current_dir(root)
            .args([
                "train",
                "--config",
                "assets/configs/tiny-vision.toml",
                "--out",
            ])
            .arg(&out),
    );
    assert!(out.join("teacher/eval.json").exists());
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    for who in ["student", "teacher"] {
        assert_eq!(eval[who].as_array().unwrap().len(), 3, "{eval}");
    }
    assert_teacher_rows_are_its_own(&out.join("teacher"), &out.join("eval.json"));
    let again = unidex()
        .args(["train", "--resume", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(
        !again.status.success() && err.contains("already holds a finished vision run"),
        "{err}"
    );
}

/// A vision run killed inside vision GiGSL (after its fine-tuning and its first specialist, inside
/// the second) and run again loads the finished pieces with their RNG positions, recomputes the
/// rest and ends with the bytes of an uninterrupted run.
#[test]
fn a_vision_run_killed_inside_gigsl_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let teacher = tiny_pipeline_teacher(dir.path());
    let ppo = "num_envs = 4\nrollout_steps = 8\nminibatches = 2\nepochs = 2\n";
    let extra = format!(
        "\n[finetune]\niterations = 2\n\n[finetune.ppo]\n{ppo}\n[gigsl]\ncycles = 1\n\
         distill_updates = 4\n\n[gigsl.specialist]\niterations = 40\n\n[gigsl.specialist.ppo]\n{ppo}"
    );
    let cfg = vision_config_plus(dir.path(), &teacher, "gigsl.toml", &extra);
    let full = run_vision(&cfg, &dir.path().join("full"));
    let killed = dir.path().join("killed");
    let child = unidex()
        .args(["vision", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&killed)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    kill_when_exists(
        child,
        &killed.join("gigsl/cycle-1/specialist-00/rng.json"),
        "the first specialist never finished",
    );
    assert!(
        !killed.join("gigsl/cycle-1/specialist-01/rng.json").exists(),
        "the kill landed after the second specialist"
    );
    let resumed = unidex()
        .args(["vision", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&killed)
        .output()
        .unwrap();
    assert!(resumed.status.success(), "{resumed:?}");
    let said = String::from_utf8_lossy(&resumed.stdout);
    assert!(said.contains("specialist 0 loaded from"), "{said}");
    assert_same_files(
        &full,
        &killed,
        &[
            "eval.json",
            "finetune/student.safetensors",
            "gigsl/cycle-1/specialist-01/student.safetensors",
            "gigsl/cycle-1/specialist-01/rng.json",
            "gigsl/cycle-1/generalist/student.safetensors",
            "gigsl/cycle-1/generalist/critic.safetensors",
            "gigsl/cycle-1/generalist/metrics.jsonl",
        ],
        "the resumed and the uninterrupted run",
    );
}
