//! `unidex train --fork RUN --fork-at STAGE`: a new pipeline run that starts from another run's
//! finished stages before `STAGE` (copied, with their records) and computes `STAGE` and everything
//! after it with its own config — e.g. one `SG_1` and its specialists distilled two ways, without
//! training the curriculum twice.
//!
//! The copied stages were made by the source's config; the fork records that config's identity,
//! the first field where the two differ and the stages it copied (`pipeline.json`, `forked_from`),
//! and refuses a config whose stages up to `STAGE` are not the source's (another stage list).
//! `STAGE` may also be a stage the source has not run, such as a further GiGSL cycle of a finished
//! run: every finished stage is then copied, and `STAGE` must be the one that follows them. A
//! changed field that the copied stages read (the seed, the tasks, the curriculum) is not caught:
//! the recorded first difference says which field to check. With the source's own config, a fork
//! ends bit-identical to the source.

use std::path::{Path, PathBuf};

use super::manifest::{
    config_sha256, first_difference, write_stage_result, ForkRecord, Manifest, StageRecord,
};
use super::run::{existing, ready_stages, run_dir_error};
use super::stage_env::stages_dir;
use super::stage_lock::LOCK_FILE;
use crate::train::run_dir::io;
use crate::train::{RunDir, TrainConfig};
use crate::Result;

/// Copies the folder `from` to `to` (which must not exist), file by file, leaving out stage locks.
fn copy_tree(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(io(to))?;
    for entry in std::fs::read_dir(from).map_err(io(from))? {
        let entry = entry.map_err(io(from))?;
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        let kind = entry.file_type().map_err(io(&src))?;
        if kind.is_dir() {
            copy_tree(&src, &dst)?;
        } else if entry.file_name() != LOCK_FILE {
            std::fs::copy(&src, &dst).map_err(io(&src))?;
        }
    }
    Ok(())
}

/// True when the stage folder name `name` (`NNN-label`) is `at`, given as the name or the label.
fn is_stage(name: &str, at: &str) -> bool {
    name == at || name.split_once('-').is_some_and(|(_, label)| label == at)
}

/// The stage records of `m` before the one named `at`, or all of them when `at` is not among them
/// (a stage the source has not run, e.g. a further GiGSL cycle).
fn records_before<'m>(m: &'m Manifest, at: &str) -> &'m [StageRecord] {
    match m.stages.iter().position(|s| is_stage(&s.name, at)) {
        Some(k) => &m.stages[..k],
        None => &m.stages,
    }
}

/// The stage names joined by commas, or "none".
fn names<'a>(names: impl IntoIterator<Item = &'a str>) -> String {
    let list: Vec<&str> = names.into_iter().collect();
    if list.is_empty() {
        "none".into()
    } else {
        list.join(", ")
    }
}

/// Creates the pipeline run of `cfg` at `root` (which must not exist, or be an empty folder) from
/// the finished stages of the run at `from` before its stage `at` (all of them when `at` is a stage
/// the source has not run, which must then be one that follows them under `cfg`, e.g. a GiGSL
/// cycle more than the source ran): copies their folders, rewrites
/// their `result.json` for `cfg`, and writes `config.toml` and a manifest holding their records and
/// a [`ForkRecord`]. Runs no stage: `run_pipeline` with `resume` continues from `at`. Built in a
/// temporary sibling folder renamed into place, so a killed fork leaves no half run.
pub fn fork_pipeline(cfg: &TrainConfig, root: &Path, from: &Path, at: &str) -> Result<ForkRecord> {
    if cfg.pipeline.is_none() {
        return Err(run_dir_error(
            root,
            "the config has no [pipeline] section: only a pipeline run forks".into(),
        ));
    }
    if root.exists() {
        let empty = root.is_dir() && std::fs::read_dir(root).map_err(io(root))?.next().is_none();
        if !empty {
            return Err(run_dir_error(
                root,
                "already exists: a fork starts a new run folder (choose another --out)".into(),
            ));
        }
    }
    let (source_cfg, source) = existing(from)?;
    let copied = records_before(&source, at);
    let name = root
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    let tmp: PathBuf = root.with_file_name(format!(".{name}.fork-tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    let record = ForkRecord {
        run: from.display().to_string(),
        config_sha256: config_sha256(&source_cfg),
        first_difference: first_difference(&source_cfg, cfg),
        stages: copied.iter().map(|s| s.name.clone()).collect(),
    };
    let built = (|| -> Result<()> {
        RunDir::new(&tmp).init(cfg)?;
        for rec in copied {
            let dst = stages_dir(&tmp).join(&rec.name);
            copy_tree(&stages_dir(from).join(&rec.name), &dst)?;
            write_stage_result(&dst, cfg, rec)?;
        }
        let mut m = Manifest::new(cfg);
        m.stages = copied.to_vec();
        m.forked_from = Some(record.clone());
        m.save(&tmp)?;
        // The stage after the copied ones must be `at` under this config too.
        let next = ready_stages(&tmp)?;
        if !next.iter().any(|n| is_stage(n, at)) {
            let next = names(next.iter().map(String::as_str));
            return Err(run_dir_error(
                root,
                format!(
                    "`{at}` is neither a finished stage of {} ({}) nor, under this config, a stage \
                     that follows the copied ones (those are: {next}; first difference of the \
                     configs: `{}`)",
                    from.display(),
                    names(source.stages.iter().map(|s| s.name.as_str())),
                    record.first_difference.as_deref().unwrap_or("none")
                ),
            ));
        }
        Ok(())
    })();
    if let Err(e) = built {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    if root.exists() {
        std::fs::remove_dir(root).map_err(io(root))?;
    }
    std::fs::rename(&tmp, root).map_err(io(root))?;
    Ok(record)
}
