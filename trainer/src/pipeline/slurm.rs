//! The Slurm executor of `unidex train --executor slurm`: the driver submits the stages that are
//! ready (one batch: a single stage, or the specialists of one GiGSL iteration) as one `sbatch` job
//! array against the shared run folder, each array task running `unidex stage --run RUN --stage
//! NAME`, waits for their `result.json` files, adopts them and goes on. A task that leaves the queue
//! without a result is an error naming its stage, Slurm job id and log. Each stage takes its
//! folder's lock ([`super::stage_lock`]), so a stage never runs twice at once. Each stage's seed
//! comes from its label, so the run is bit-identical to the local pool's.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use crate::{Result, TrainError};

/// How stages are submitted.
#[derive(Clone, Debug, PartialEq)]
pub struct SlurmOptions {
    /// The `unidex` binary the jobs run (the driver's own by default); it must be reachable at this
    /// path from the compute nodes, as must the run folder.
    pub bin: PathBuf,
    /// Extra `sbatch` arguments (e.g. `--partition=cpu`, `--cpus-per-task=8`, `--time=04:00:00`).
    pub sbatch_args: Vec<String>,
    /// How often the queue and the stage folders are polled.
    pub poll: Duration,
}

impl SlurmOptions {
    /// Options running this process's own binary, polling every 5 s.
    pub fn with_current_exe() -> Result<Self> {
        let bin = std::env::current_exe().map_err(|source| TrainError::Io {
            path: PathBuf::from("/proc/self/exe"),
            source,
        })?;
        Ok(SlurmOptions {
            bin,
            sbatch_args: Vec::new(),
            poll: Duration::from_secs(5),
        })
    }
}

/// Where the pipeline's stages run.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Executor {
    /// In this process, on a pool of `pipeline.workers` threads (the default).
    #[default]
    Local,
    /// As Slurm job arrays.
    Slurm(SlurmOptions),
}

fn slurm_error(path: &Path, message: String) -> TrainError {
    TrainError::RunDir {
        path: path.to_path_buf(),
        message,
    }
}

/// The folder of the batch scripts and the jobs' logs: `RUN_DIR/slurm/`.
pub fn slurm_dir(root: &Path) -> PathBuf {
    root.join("slurm")
}

fn quoted(path: &Path) -> Result<String> {
    let s = path.display().to_string();
    if s.contains('\'') {
        return Err(slurm_error(
            path,
            "a path given to Slurm may not contain a single quote".into(),
        ));
    }
    Ok(format!("'{s}'"))
}

/// The batch script of one array: task `k` runs stage `names[k]`. Paths are absolute.
pub fn batch_script(opts: &SlurmOptions, root: &Path, names: &[String]) -> Result<String> {
    let logs = slurm_dir(root).join("%A_%a.log");
    let job_name = root
        .file_name()
        .map_or("run".into(), |n| n.to_string_lossy().into_owned());
    let mut s = format!(
        "#!/bin/sh\n#SBATCH --job-name=unidex-{}\n#SBATCH --output={}\n#SBATCH --array=0-{}\n\
         set -e\ncase \"$SLURM_ARRAY_TASK_ID\" in\n",
        job_name.replace(|c: char| !c.is_ascii_alphanumeric() && c != '-', "_"),
        logs.display(),
        names.len() - 1
    );
    for (k, n) in names.iter().enumerate() {
        s += &format!("  {k}) stage={n} ;;\n");
    }
    s += "  *) echo \"no stage for array task $SLURM_ARRAY_TASK_ID\" >&2; exit 2 ;;\nesac\n";
    s += &format!(
        "exec {} stage --run {} --stage \"$stage\"\n",
        quoted(&opts.bin)?,
        quoted(root)?
    );
    Ok(s)
}

/// Submits `names` (stage folder names) as one job array; returns the array's job id.
pub fn submit(opts: &SlurmOptions, root: &Path, names: &[String]) -> Result<String> {
    let dir = slurm_dir(root);
    std::fs::create_dir_all(&dir).map_err(|source| TrainError::Io {
        path: dir.clone(),
        source,
    })?;
    let script = dir.join(format!("{}.sh", names[0]));
    crate::train::run_dir::write_atomic(&script, batch_script(opts, root, names)?.as_bytes())?;
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(&opts.sbatch_args)
        .arg(&script)
        .output()
        .map_err(|e| {
            slurm_error(
                &script,
                format!("could not run sbatch ({e}); is Slurm installed and on PATH?"),
            )
        })?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(slurm_error(
            &script,
            format!(
                "sbatch failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        ));
    }
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let id = stdout.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(slurm_error(
            &script,
            format!("sbatch printed {stdout:?}, expected a job id"),
        ));
    }
    Ok(id)
}

/// The array tasks of job `array` that Slurm still lists (pending or running), by task index.
pub fn queued_tasks(array: &str) -> Result<BTreeSet<usize>> {
    let out = Command::new("squeue")
        .args(["-h", "-r", "-j", array, "-o", "%K"])
        .output()
        .map_err(|e| {
            slurm_error(
                Path::new("squeue"),
                format!("could not run squeue ({e}) for job {array}"),
            )
        })?;
    if !out.status.success() {
        // A job Slurm no longer knows ("Invalid job id specified"): nothing is queued.
        return Ok(BTreeSet::new());
    }
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.trim().parse().ok())
        .collect())
}

/// `JobState=… ExitCode=…` of array task `task` of job `array`, while Slurm remembers it.
pub fn task_state(array: &str, task: usize) -> String {
    let out = Command::new("scontrol")
        .args(["show", "job", &format!("{array}_{task}")])
        .output();
    let Ok(out) = out else {
        return "state unknown (scontrol could not run)".into();
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let fields: Vec<&str> = text
        .split_whitespace()
        .filter(|w| w.starts_with("JobState=") || w.starts_with("ExitCode="))
        .collect();
    if fields.is_empty() {
        "state unknown (no longer known to Slurm)".into()
    } else {
        fields.join(" ")
    }
}

/// The log of array task `task` of job `array`.
pub fn task_log(root: &Path, array: &str, task: usize) -> PathBuf {
    slurm_dir(root).join(format!("{array}_{task}.log"))
}

/// Sleeps one poll interval.
pub fn pause(opts: &SlurmOptions) {
    std::thread::sleep(opts.poll);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_batch_script_maps_each_array_task_to_its_stage() {
        let opts = SlurmOptions {
            bin: "/opt/unidex/bin/unidex".into(),
            sbatch_args: vec![],
            poll: Duration::from_secs(1),
        };
        let names = vec![
            "007-gigsl1-specialist-00".to_string(),
            "008-gigsl1-specialist-01".to_string(),
        ];
        let s = batch_script(&opts, Path::new("/shared/runs/r 1"), &names).unwrap();
        assert!(s.contains("#SBATCH --array=0-1\n"), "{s}");
        assert!(
            s.contains("#SBATCH --output=/shared/runs/r 1/slurm/%A_%a.log"),
            "{s}"
        );
        assert!(s.contains("#SBATCH --job-name=unidex-r_1\n"), "{s}");
        assert!(
            s.contains("  0) stage=007-gigsl1-specialist-00 ;;\n"),
            "{s}"
        );
        assert!(
            s.contains("  1) stage=008-gigsl1-specialist-01 ;;\n"),
            "{s}"
        );
        assert!(
            s.ends_with(
                "exec '/opt/unidex/bin/unidex' stage --run '/shared/runs/r 1' --stage \"$stage\"\n"
            ),
            "{s}"
        );
        let e = batch_script(&opts, Path::new("/runs/it's"), &names)
            .unwrap_err()
            .to_string();
        assert!(e.contains("single quote") && e.contains("it's"), "{e}");
    }
}
