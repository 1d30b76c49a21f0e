//! Helpers shared by the CLI tests: the `unidex` binary, running it to success, and killing a
//! running child with SIGKILL once a file appears.

#![allow(dead_code)] // each test file uses a subset

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// The `unidex` binary built for these tests.
pub fn unidex() -> Command {
    Command::new(env!("CARGO_BIN_EXE_unidex"))
}

/// Runs `cmd`, asserts it succeeded (printing its stdout and stderr if not), returns its stdout.
pub fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Trains `assets/configs/tiny.toml` into `dir/teacher` (a state teacher for the student tests);
/// returns the run folder.
pub fn tiny_teacher(dir: &Path) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let teacher = dir.join("teacher");
    run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(root.join("assets/configs/tiny.toml"))
            .arg("--out")
            .arg(&teacher),
    );
    teacher
}

/// Asserts that each of `files` has the same bytes in folders `a` and `b` (`what` names the pair
/// in the message, e.g. "the resumed and the uninterrupted run").
pub fn assert_same_files(a: &Path, b: &Path, files: &[&str], what: &str) {
    for f in files {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs between {what}"
        );
    }
}

/// Waits (at most 300 s, else fails with `what`) until `path` exists, then kills `child` with
/// SIGKILL and reaps it.
pub fn kill_when_exists(mut child: Child, path: &Path, what: &str) {
    let t0 = Instant::now();
    while !path.exists() {
        assert!(t0.elapsed() < Duration::from_secs(300), "{what}");
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
}

/// Trains `assets/configs/tiny.toml` with a tiny `[geometry]` section (a geometry-aware teacher,
/// whose observation holds z = E(P_0)) into `dir/teacher-geo`; returns the run folder.
pub fn tiny_geometry_teacher(dir: &Path) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tiny = std::fs::read_to_string(root.join("assets/configs/tiny.toml")).unwrap();
    let geo = "\n[geometry]\nenabled = true\nsamples = 8\n\n[geometry.ae]\npoints = 32\n\
               encoder = [16, 64]\ndecoder = [32]\nepochs = 3\nbatch = 4\nseed = 1\n";
    let cfg = dir.join("teacher-geo.toml");
    std::fs::write(&cfg, format!("{tiny}{geo}")).unwrap();
    let out = dir.join("teacher-geo");
    run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out),
    );
    out
}

/// Asserts that the `teacher` rows of a student run's `eval.json` are exactly the teacher run's
/// own evaluation (same splits, episodes, successes and mean rewards).
pub fn assert_teacher_rows_are_its_own(teacher: &Path, student_eval: &Path) {
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
    };
    let (own, student) = (read(&teacher.join("eval.json")), read(student_eval));
    let rows = student["teacher"].as_array().unwrap();
    let own = own.as_array().unwrap();
    assert_eq!(rows.len(), own.len());
    for (mine, theirs) in own.iter().zip(rows) {
        for key in [
            "split",
            "episodes",
            "successes",
            "sticky_successes",
            "mean_reward",
        ] {
            assert_eq!(mine[key], theirs[key], "{key}: {mine} vs {theirs}");
        }
    }
}

/// Every tensor of a safetensors file by name (file bytes also hold metadata such as the thread
/// count, which differs between runs that must agree tensor for tensor).
pub fn tensors(path: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(name, view)| (name, view.data().to_vec()))
        .collect()
}
