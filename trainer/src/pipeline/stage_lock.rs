//! A stage is locked while it runs: `RUN_DIR/stages/NNN-label/lock` names the process that holds it
//! (host, pid and its start time, the Slurm job when there is one), so no stage ever runs twice at
//! once — from two `unidex stage` processes, a local pool and a Slurm job, or two Slurm jobs. A lock
//! whose holder is gone (a killed process on this host, a Slurm job no longer in the queue) is stale
//! and taken over; one held by a live process is an error naming it.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use crate::train::run_dir::io;
use crate::{Result, TrainError};

/// The lock file's name inside a stage folder.
pub const LOCK_FILE: &str = "lock";

/// Who holds a stage's lock (the lock file's JSON).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LockHolder {
    /// Host name (`/proc/sys/kernel/hostname`).
    pub host: String,
    /// Process id on that host.
    pub pid: u32,
    /// The process's start time (clock ticks since boot, `/proc/PID/stat` field 22), so a recycled
    /// pid is not mistaken for the holder; absent where `/proc` is not readable.
    pub start_ticks: Option<u64>,
    /// `SLURM_JOB_ID` of the holder when it runs inside a Slurm job.
    pub slurm_job: Option<String>,
    /// When the lock was taken (s since the Unix epoch; informational).
    pub since_unix_s: u64,
}

impl LockHolder {
    /// This process.
    pub fn me() -> Self {
        let pid = std::process::id();
        LockHolder {
            host: host_name(),
            pid,
            start_ticks: start_ticks(pid),
            slurm_job: std::env::var("SLURM_JOB_ID").ok().filter(|s| !s.is_empty()),
            since_unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
        }
    }

    /// Whether the holder is still running, as far as this host can tell: a Slurm job is alive
    /// while `squeue` lists it (when `squeue` can be asked); a process of this host while its pid
    /// runs with the same start time. A process of another host without a Slurm job cannot be
    /// checked and counts as alive.
    pub fn alive(&self) -> bool {
        if let Some(job) = &self.slurm_job {
            if let Some(listed) = slurm_job_listed(job) {
                return listed;
            }
        }
        if self.host != host_name() {
            return true;
        }
        match start_ticks(self.pid) {
            None => false,
            Some(t) => self.start_ticks.is_none_or(|mine| mine == t),
        }
    }

    /// The holder in words, for messages.
    pub fn describe(&self) -> String {
        let job = self
            .slurm_job
            .as_ref()
            .map_or(String::new(), |j| format!(", Slurm job {j}"));
        format!(
            "pid {} on host {}{job}, since {} s after the epoch",
            self.pid, self.host, self.since_unix_s
        )
    }
}

/// A held lock; dropping it removes the lock file.
#[derive(Debug)]
pub struct StageLock {
    path: PathBuf,
}

impl Drop for StageLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn lock_error(path: &Path, message: String) -> TrainError {
    TrainError::RunDir {
        path: path.to_path_buf(),
        message,
    }
}

/// Takes the lock of the stage folder `dir` for this process. The lock file is written under a
/// temporary name and hard-linked into place, which fails when a lock exists, so two processes
/// never both take it; an existing lock whose holder is gone ([`LockHolder::alive`]) is moved
/// aside and taken over (with a warning on stderr), one whose holder runs is an error naming it.
pub fn acquire(dir: &Path) -> Result<StageLock> {
    let path = dir.join(LOCK_FILE);
    let me = LockHolder::me();
    let tmp = dir.join(format!("{LOCK_FILE}.{}.tmp", me.pid));
    let text = serde_json::to_string_pretty(&me).expect("lock serialises");
    std::fs::write(&tmp, text).map_err(io(&tmp))?;
    let taken = (|| {
        for _ in 0..2 {
            match std::fs::hard_link(&tmp, &path) {
                Ok(()) => return Ok(StageLock { path: path.clone() }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(io(&path)(e)),
            }
            let holder = read_holder(&path)?;
            if holder.alive() {
                return Err(lock_error(
                    &path,
                    format!(
                        "the stage is running ({}); wait for it, or remove this file if that \
                         process is gone",
                        holder.describe()
                    ),
                ));
            }
            // Move the stale lock aside, then check that what moved is the stale holder's (and not
            // a lock another process took in between, which goes back).
            let aside = dir.join(format!("{LOCK_FILE}.stale.{}", me.pid));
            std::fs::rename(&path, &aside).map_err(io(&path))?;
            if read_holder(&aside)? != holder {
                let _ = std::fs::hard_link(&aside, &path);
                let _ = std::fs::remove_file(&aside);
                continue;
            }
            eprintln!(
                "warning: {}: taking over a stale lock ({} is gone)",
                path.display(),
                holder.describe()
            );
            let _ = std::fs::remove_file(&aside);
        }
        Err(lock_error(
            &path,
            "another process took the lock while a stale one was being removed".into(),
        ))
    })();
    let _ = std::fs::remove_file(&tmp);
    taken
}

/// The holder of the stage folder `dir`'s lock when it is held by a live process; `None` when
/// there is no lock or its holder is gone.
pub fn live_holder(dir: &Path) -> Result<Option<LockHolder>> {
    let path = dir.join(LOCK_FILE);
    match std::fs::metadata(&path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        _ => {}
    }
    match read_holder(&path) {
        Ok(h) => Ok(h.alive().then_some(h)),
        // Released between the two looks: the stage just finished.
        Err(TrainError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

/// The holder named by the lock file at `path`.
pub fn read_holder(path: &Path) -> Result<LockHolder> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| {
        lock_error(
            path,
            format!("is not a stage lock ({e}); expected host, pid, start_ticks, slurm_job, since_unix_s"),
        )
    })
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

/// Field 22 of `/proc/PID/stat` (the start time in clock ticks), `None` when the process does not
/// exist or `/proc` cannot be read.
fn start_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after the last ')'.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(19)?.parse().ok()
}

/// Whether `squeue` lists Slurm job `job` (pending or running); `None` when `squeue` cannot be run.
fn slurm_job_listed(job: &str) -> Option<bool> {
    let out = Command::new("squeue")
        .args(["-h", "-j", job, "-o", "%i"])
        .output()
        .ok()?;
    // A job Slurm has forgotten is an error ("Invalid job id specified"): not listed.
    Some(out.status.success() && !String::from_utf8_lossy(&out.stdout).trim().is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_holder_and_is_released_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let lock = acquire(dir.path()).unwrap();
        let holder = read_holder(&dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(holder.pid, std::process::id());
        assert!(holder.alive());
        let e = acquire(dir.path()).unwrap_err().to_string();
        assert!(e.contains("lock") && e.contains("is running"), "{e}");
        drop(lock);
        assert!(!dir.path().join(LOCK_FILE).exists());
        let again = acquire(dir.path()).unwrap();
        drop(again);
        // No temporary files are left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn a_lock_of_a_dead_process_is_stale_and_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        // A child that has exited: its pid no longer runs (or runs with another start time).
        let mut child = Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        let dead = LockHolder {
            pid,
            start_ticks: Some(1),
            slurm_job: None,
            ..LockHolder::me()
        };
        assert!(!dead.alive());
        let path = dir.path().join(LOCK_FILE);
        std::fs::write(&path, serde_json::to_string(&dead).unwrap()).unwrap();
        let lock = acquire(dir.path()).unwrap();
        assert_eq!(read_holder(&path).unwrap().pid, std::process::id());
        drop(lock);
        // A recycled pid (this process, another start time) is not the holder either.
        let recycled = LockHolder {
            start_ticks: Some(u64::MAX),
            ..LockHolder::me()
        };
        assert!(!recycled.alive());
    }

    #[test]
    fn a_lock_of_another_host_is_held_and_a_damaged_lock_names_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(LOCK_FILE);
        let other = LockHolder {
            host: "another-host.invalid".into(),
            slurm_job: None,
            ..LockHolder::me()
        };
        std::fs::write(&path, serde_json::to_string(&other).unwrap()).unwrap();
        let e = acquire(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("another-host.invalid") && e.contains("lock"),
            "{e}"
        );
        std::fs::write(&path, b"junk").unwrap();
        let e = acquire(dir.path()).unwrap_err().to_string();
        assert!(e.contains("not a stage lock") && e.contains("lock"), "{e}");
    }
}
