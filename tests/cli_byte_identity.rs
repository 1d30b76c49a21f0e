//! Every file `unidex train` and `unidex export` write for a config and seed is byte-identical
//! across processes (a user checks determinism with `sha256sum`), except the documented wall-clock
//! fields (`wall_s`, `steps_per_s`, `sim_s`, `policy_s`, `update_s`) of the JSON files; a run on another thread count differs only
//! in the recorded thread count. Regression test: safetensors metadata used to be written in
//! hash-map order, so two identical runs gave checkpoints with different bytes.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::{run_ok, unidex};
use sha2::{Digest, Sha256};

/// JSON fields that hold wall-clock time (docs/architecture.md, "Determinism").
const WALL_CLOCK_FIELDS: [&str; 5] = ["wall_s", "steps_per_s", "sim_s", "policy_s", "update_s"];

fn tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/configs/tiny.toml")
}

/// Trains the config at `config` into `dir/run` and exports it to `dir/policy.udx`.
fn train_and_export(config: &Path, dir: &Path) {
    let run = dir.join("run");
    run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(config)
            .arg("--out")
            .arg(&run),
    );
    run_ok(
        unidex()
            .args(["export", "--calibration-episodes", "2", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(dir.join("policy.udx")),
    );
}

fn files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

fn strip(v: &mut serde_json::Value, keys: &[&str]) {
    match v {
        serde_json::Value::Object(o) => {
            for k in keys {
                o.remove(*k);
            }
            o.values_mut().for_each(|x| strip(x, keys));
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(|x| strip(x, keys)),
        _ => {}
    }
}

/// The bytes that must be identical: JSON files without their wall-clock fields, every other file
/// as it is.
fn comparable(path: &Path) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap();
    let name = path.to_string_lossy();
    let json = |text: &str| {
        let mut v: serde_json::Value = serde_json::from_str(text).unwrap();
        strip(&mut v, &WALL_CLOCK_FIELDS);
        v.to_string()
    };
    if name.ends_with(".jsonl") {
        let text = String::from_utf8(bytes).unwrap();
        text.lines()
            .map(json)
            .collect::<Vec<_>>()
            .join("\n")
            .into_bytes()
    } else if name.ends_with(".json") {
        json(&String::from_utf8(bytes).unwrap()).into_bytes()
    } else {
        bytes
    }
}

fn digests(root: &Path) -> BTreeMap<PathBuf, String> {
    files(root)
        .into_iter()
        .map(|f| {
            let h = Sha256::digest(comparable(&root.join(&f)));
            let hex = h.iter().map(|b| format!("{b:02x}")).collect();
            (f, hex)
        })
        .collect()
}

/// A safetensors file's tensors (name → bytes) and metadata without `threads` and with the
/// `threads` entry of its `config` removed.
fn without_thread_count(path: &Path) -> (BTreeMap<String, Vec<u8>>, BTreeMap<String, String>) {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let tensors = st
        .tensors()
        .into_iter()
        .map(|(n, t)| (n, t.data().to_vec()))
        .collect();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta: BTreeMap<String, String> = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    meta.remove("threads");
    if let Some(c) = meta.get_mut("config") {
        let mut v: serde_json::Value = serde_json::from_str(c).unwrap();
        strip(&mut v, &["threads"]);
        *c = v.to_string();
    }
    (tensors, meta)
}

#[test]
fn two_tiny_runs_write_byte_identical_files_and_thread_count_changes_only_its_record() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    train_and_export(&tiny(), &a);
    train_and_export(&tiny(), &b);
    let (da, db) = (digests(&a), digests(&b));
    assert!(
        da.keys().any(|f| f.ends_with("model.safetensors")),
        "{:?}",
        da.keys()
    );
    assert!(da.contains_key(Path::new("policy.udx")));
    assert!(da.contains_key(Path::new("policy.golden.json")));
    assert_eq!(da.keys().collect::<Vec<_>>(), db.keys().collect::<Vec<_>>());
    for (f, h) in &da {
        assert_eq!(
            h,
            &db[f],
            "{} differs between two identical runs",
            f.display()
        );
    }
    // The checkpoints' raw bytes too (no field of a safetensors file is excluded).
    for f in da
        .keys()
        .filter(|f| f.to_string_lossy().ends_with(".safetensors"))
    {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{}",
            f.display()
        );
    }

    // One thread instead of two: the same weights, blob and golden vectors; only the recorded
    // thread count (the run's config, the one exported beside the blob, and the checkpoint
    // metadata) differs.
    let text = std::fs::read_to_string(tiny()).unwrap();
    assert!(text.contains("threads = 2"));
    let one = dir.path().join("tiny-1-thread.toml");
    std::fs::write(&one, text.replace("threads = 2", "threads = 1")).unwrap();
    train_and_export(&one, &c);
    let dc = digests(&c);
    assert_eq!(da.keys().collect::<Vec<_>>(), dc.keys().collect::<Vec<_>>());
    for (f, h) in &da {
        let name = f.to_string_lossy();
        if name.ends_with(".safetensors") {
            assert_eq!(
                without_thread_count(&a.join(f)),
                without_thread_count(&c.join(f)),
                "{name}"
            );
        } else if name.ends_with("config.toml") || name.ends_with(".run.toml") {
            let norm = |p: &Path| {
                std::fs::read_to_string(p)
                    .unwrap()
                    .replace("threads = 1", "threads = 2")
            };
            assert_eq!(norm(&a.join(f)), norm(&c.join(f)));
        } else {
            assert_eq!(h, &dc[f], "{name} differs between 2 and 1 threads");
        }
    }
}
