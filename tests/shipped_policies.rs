//! Every policy shipped in `assets/policies/` is intact (its `SHA256SUMS`), runs through the
//! runtime in one recorded episode, and that recording replays bit-exactly; `unidex demo` (the
//! README's main job) runs the default one on every split.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

mod common;
use common::{run_ok, unidex};

fn shipped() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/policies");
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    dirs
}

#[test]
fn every_shipped_policy_matches_its_checksums_rolls_out_and_replays() {
    let dirs = shipped();
    assert!(!dirs.is_empty(), "no policy in assets/policies");
    let tmp = tempfile::tempdir().unwrap();
    for dir in dirs {
        let sums = std::fs::read_to_string(dir.join("SHA256SUMS")).unwrap();
        let mut files = Vec::new();
        for line in sums.lines().filter(|l| !l.trim().is_empty()) {
            let (hex, name) = line.split_once("  ").expect("`<sha256>  <file>` lines");
            let bytes = std::fs::read(dir.join(name)).unwrap();
            let got: String = Sha256::digest(&bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            assert_eq!(
                got,
                hex,
                "{}: {name} does not match SHA256SUMS",
                dir.display()
            );
            files.push(name.to_string());
        }
        for needed in ["policy.udx", "policy.run.toml", "PROVENANCE.md"] {
            assert!(dir.join(needed).exists(), "{}: no {needed}", dir.display());
            assert!(
                needed == "PROVENANCE.md" || files.iter().any(|f| f == needed),
                "{}: {needed} is not in SHA256SUMS",
                dir.display()
            );
        }
        // Roll it out on the first category it was trained on (`categories` of its run config).
        let run_toml = std::fs::read_to_string(dir.join("policy.run.toml")).unwrap();
        let category = run_toml
            .lines()
            .find_map(|l| l.trim().strip_prefix("categories = [\""))
            .and_then(|rest| rest.split('"').next())
            .unwrap_or("box")
            .to_string();
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let rec = tmp.path().join(format!("{name}.mcap"));
        let out = run_ok(
            unidex()
                .args([
                    "rollout",
                    "--episodes",
                    "1",
                    "--categories",
                    &category,
                    "--policy",
                ])
                .arg(dir.join("policy.udx"))
                .arg("--record")
                .arg(&rec),
        );
        assert!(out.contains("success "), "{out}");
        let replay = run_ok(unidex().arg("replay").arg(&rec));
        assert!(replay.contains("replayed bit-exactly"), "{replay}");
    }
}

/// The README's main job: `unidex demo` runs the shipped policy on each split of its run, prints
/// the success table and records one episode per split, each replaying bit-exactly.
#[test]
fn the_demo_prints_a_table_per_split_and_its_episodes_replay() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("runs").join("demo");
    let text = run_ok(
        unidex()
            .args(["demo", "--episodes", "2", "--out"])
            .arg(&out),
    );
    for split in ["train", "unseen objects", "unseen categories"] {
        assert!(
            text.lines()
                .any(|l| l.starts_with(&format!("| {split}")) && l.contains("| 2 |")),
            "{split}: {text}"
        );
    }
    for f in ["train", "unseen-objects", "unseen-categories"] {
        let replay = run_ok(
            unidex()
                .arg("replay")
                .arg(out.join(format!("demo-{f}.mcap"))),
        );
        assert!(replay.contains("replayed bit-exactly"), "{replay}");
    }
}
