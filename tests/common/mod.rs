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
