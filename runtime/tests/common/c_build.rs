//! Builds a C host of the runtime: the crate as a staticlib (with `capi`), then `source` compiled
//! against `include/unidex_runtime.h` and linked with it. Shared by the runtime's C-example test
//! and the workspace's SIL-through-the-C-ABI test (included with `#[path]`).

use std::path::{Path, PathBuf};
use std::process::Command;

/// Compiles `source` (a C file) into `out/<name>` against the runtime at `runtime_dir` (the
/// crate's folder); returns the executable's path. Panics with the compiler's output on failure.
pub fn build_c_host(runtime_dir: &Path, source: &Path, out: &Path, name: &str) -> PathBuf {
    std::fs::create_dir_all(out).unwrap();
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
        .arg(runtime_dir.join("src/lib.rs"))
        .output()
        .expect("run rustc");
    let stderr = String::from_utf8_lossy(&built.stderr);
    assert!(built.status.success(), "rustc failed:\n{stderr}");
    let native: Vec<String> = stderr
        .lines()
        .find_map(|l| l.split("native-static-libs:").nth(1))
        .map(|s| s.split_whitespace().map(String::from).collect())
        .unwrap_or_default();
    let exe = out.join(name);
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let compiled = Command::new(cc)
        .args(["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(runtime_dir.join("include"))
        .arg(source)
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
    exe
}
