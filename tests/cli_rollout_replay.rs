//! The scripted rollout end to end: `unidex rollout --record` then `unidex replay`, and a damaged
//! log makes `replay` fail with a message naming the file. (The README's main job, the shipped
//! policy, is `tests/shipped_policies.rs`.)

mod common;
use common::unidex;

#[test]
fn rollout_records_and_replay_verifies() {
    let dir = tempfile::tempdir().unwrap();
    // A folder that does not exist yet, as in the README command (`runs/demo.mcap`).
    let log = dir.path().join("runs").join("demo.mcap");
    let out = unidex()
        .args(["rollout", "--episodes", "1", "--seed", "4", "--record"])
        .arg(&log)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rollout failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("success"));
    let out = unidex().arg("replay").arg(&log).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "replay failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("200 steps replayed bit-exactly"),
        "{stdout}"
    );

    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out = unidex().arg("replay").arg(&cut).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cut.mcap") && err.contains("complete steps"),
        "{err}"
    );
}

#[test]
fn unknown_category_is_a_clear_error() {
    let out = unidex()
        .args(["rollout", "--episodes", "1", "--categories", "teapot"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown category `teapot`"));
}
