//! The C example (`examples/c/update_loop.c`, a ros2_control-style `update()` loop) compiles
//! against the generated header and the crate built as a staticlib, and runs 2,000 ticks of a
//! real policy within the limits.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
#[path = "common/c_build.rs"]
mod c_build;
mod common;

use std::path::Path;
use std::process::Command;

#[test]
fn c_example_builds_and_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("capi_c_example");
    let exe = c_build::build_c_host(
        root,
        &root.join("examples/c/update_loop.c"),
        &out,
        "update_loop",
    );

    let policy = common::Policy::random(&common::SMALL_DIMS, 404);
    let blob_path = out.join("policy.udx");
    std::fs::write(&blob_path, policy.blob()).unwrap();
    let ran = Command::new(&exe)
        .arg(&blob_path)
        .arg(common::SMALL_DIMS[0].to_string())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&ran.stdout);
    assert!(
        ran.status.success(),
        "example failed: {stdout}\n{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    assert!(stdout.starts_with("ok policy_steps=200 mode=1"), "{stdout}");
}
