//! The C example (`examples/c/update_loop.c`, a ros2_control-style `update()` loop) compiles
//! against the generated header and the crate built as a staticlib, and runs 2,000 ticks of a
//! real policy within the limits.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use std::path::Path;
use std::process::Command;

#[test]
fn c_example_builds_and_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("capi_c_example");
    std::fs::create_dir_all(&out).unwrap();
    // Without its `arm` feature (the C ABI does not use it) the library has no dependencies, so
    // rustc can build the staticlib directly.
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let lib = out.join("libunidex_runtime.a");
    let built = Command::new(&rustc)
        .args([
            "--edition",
            "2021",
            "--crate-type",
            "staticlib",
            "--crate-name",
            "unidex_runtime",
        ])
        .args([
            "--cfg",
            "feature=\"capi\"",
            "--cfg",
            "feature=\"std\"",
            "-C",
            "opt-level=2",
        ])
        .args(["--print", "native-static-libs", "-o"])
        .arg(&lib)
        .arg(root.join("src/lib.rs"))
        .output()
        .expect("run rustc");
    let stderr = String::from_utf8_lossy(&built.stderr);
    assert!(built.status.success(), "rustc failed:\n{stderr}");
    let native: Vec<String> = stderr
        .lines()
        .find_map(|l| l.split("native-static-libs:").nth(1))
        .map(|s| s.split_whitespace().map(String::from).collect())
        .unwrap_or_default();
    let exe = out.join("update_loop");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let compiled = Command::new(cc)
        .args(["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(root.join("include"))
        .arg(root.join("examples/c/update_loop.c"))
        .arg(&lib)
        .args(&native)
        .arg("-lm")
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("run cc");
    assert!(
        compiled.status.success(),
        "cc failed:\n{}",
        String::from_utf8_lossy(&compiled.stderr)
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
