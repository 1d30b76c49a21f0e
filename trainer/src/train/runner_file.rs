//! The runner's per-env episode state in a checkpoint folder (`runner.safetensors`), so a run stopped
//! in the middle of episodes (desynchronised episodes, or a checkpoint between episode ends)
//! resumes bit-identically: each env is rebuilt by replaying its actions since its reset.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, TensorView};
use unidex_sim::observation::ACTION_DIM;

use super::run_dir::write_atomic;
use crate::runner::{EnvRunner, RunnerState};
use crate::safetensors_bytes::{serialize_sorted, SafetensorsFile};
use crate::tasks::TaskSet;
use crate::{Result, TrainError};

/// The `format` metadata value of a runner-state file.
pub const RUNNER_FORMAT: &str = "unidex-runner-state";
/// Its version.
pub const RUNNER_VERSION: u32 = 1;
/// The file's name inside a checkpoint folder.
pub const RUNNER_FILE: &str = "runner.safetensors";

/// Where the runner state of checkpoint folder `dir` is.
pub fn runner_path(dir: &Path) -> PathBuf {
    dir.join(RUNNER_FILE)
}

fn view(dtype: Dtype, shape: Vec<usize>, data: &[u8]) -> TensorView<'_> {
    TensorView::new(dtype, shape, data).expect("byte length matches the shape")
}

/// Writes `state` to `path` (through a temporary name and a rename). Integers are stored as I64,
/// the actions of all envs concatenated in env order as F32.
pub fn save_runner_state(path: &Path, state: &RunnerState) -> Result<()> {
    let ints = |v: &[usize]| -> Vec<u8> {
        v.iter()
            .flat_map(|&x| (x as i64).to_le_bytes())
            .collect::<Vec<u8>>()
    };
    let (ids, lengths, steps) = (
        ints(&state.task_ids),
        ints(&state.lengths),
        ints(&state.steps),
    );
    let actions: Vec<u8> = state
        .actions
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let noise: Vec<u8> = state.noise.iter().flat_map(|v| v.to_le_bytes()).collect();
    let heights: Vec<u8> = state
        .lift_heights
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let offsets: Vec<u8> = state
        .start_offsets
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let n = state.task_ids.len();
    let mut tensors = vec![
        ("task_ids", view(Dtype::I64, vec![n], &ids)),
        ("lengths", view(Dtype::I64, vec![n], &lengths)),
        ("steps", view(Dtype::I64, vec![n], &steps)),
        (
            "actions",
            view(Dtype::F32, vec![actions.len() / 4], &actions),
        ),
    ];
    // Only runs with correlated exploration noise have one (the files of the others are unchanged).
    if !noise.is_empty() {
        tensors.push(("noise", view(Dtype::F32, vec![noise.len() / 4], &noise)));
    }
    // Only runs with the lift-target curriculum have them.
    if !heights.is_empty() {
        tensors.push((
            "lift_heights",
            view(Dtype::F32, vec![heights.len() / 4], &heights),
        ));
    }
    // Only runs with the training start jitter have them.
    if !offsets.is_empty() {
        tensors.push((
            "start_offsets",
            view(Dtype::F32, vec![offsets.len() / 4], &offsets),
        ));
    }
    let meta = BTreeMap::from([
        ("format".to_string(), RUNNER_FORMAT.to_string()),
        ("format_version".to_string(), RUNNER_VERSION.to_string()),
        ("started".to_string(), state.started.to_string()),
    ]);
    let bytes = serialize_sorted(tensors, &meta).map_err(|e| TrainError::CorruptCheckpoint {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    write_atomic(path, &bytes)
}

/// Reads a runner state written by [`save_runner_state`]; errors name the file and what is wrong.
pub fn load_runner_state(path: &Path) -> Result<RunnerState> {
    let file = SafetensorsFile::read(path)?;
    let st = file.tensors()?;
    let mismatch = |what: String| file.mismatch(what);
    if file.field("format")? != RUNNER_FORMAT {
        return Err(mismatch(format!("format is not {RUNNER_FORMAT}")));
    }
    let version = file.field("format_version")?;
    if version != RUNNER_VERSION.to_string() {
        return Err(mismatch(format!(
            "format_version {version} (this build reads {RUNNER_VERSION})"
        )));
    }
    let started = match file.field("started")? {
        "true" => true,
        "false" => false,
        other => {
            return Err(mismatch(format!(
                "started is {other:?}, expected true/false"
            )))
        }
    };
    let tensor = |name: &str, dtype: Dtype| {
        let t = st
            .tensor(name)
            .map_err(|_| mismatch(format!("tensor {name} is missing")))?;
        if t.dtype() != dtype || t.shape().len() != 1 {
            return Err(mismatch(format!(
                "tensor {name}: expected a 1-d {dtype:?} tensor"
            )));
        }
        Ok(t.data().to_vec())
    };
    let ints = |name: &str| -> Result<Vec<usize>> {
        tensor(name, Dtype::I64)?
            .chunks_exact(8)
            .map(|c| {
                let v = i64::from_le_bytes(c.try_into().expect("8 bytes"));
                usize::try_from(v).map_err(|_| mismatch(format!("tensor {name}: negative {v}")))
            })
            .collect()
    };
    let (task_ids, lengths, steps) = (ints("task_ids")?, ints("lengths")?, ints("steps")?);
    let floats = |name: &str| -> Result<Vec<f32>> {
        Ok(tensor(name, Dtype::F32)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect())
    };
    let flat = floats("actions")?;
    // Written only by runs with correlated exploration noise.
    let noise = if st.tensor("noise").is_ok() {
        floats("noise")?
    } else {
        Vec::new()
    };
    // Written only by runs with the lift-target curriculum.
    let lift_heights = if st.tensor("lift_heights").is_ok() {
        floats("lift_heights")?
    } else {
        Vec::new()
    };
    // Written only by runs with the training start jitter.
    let offsets = if st.tensor("start_offsets").is_ok() {
        floats("start_offsets")?
    } else {
        Vec::new()
    };
    let n = task_ids.len();
    if !(offsets.is_empty() || offsets.len() == n * 6) {
        return Err(mismatch(format!(
            "tensor start_offsets: {} values, expected {n} envs × 6",
            offsets.len()
        )));
    }
    let start_offsets: Vec<[f32; 6]> = offsets
        .chunks_exact(6)
        .map(|c| c.try_into().expect("6 values"))
        .collect();
    if !(lift_heights.is_empty() || lift_heights.len() == n) {
        return Err(mismatch(format!(
            "tensor lift_heights: {} values, expected one per env ({n})",
            lift_heights.len()
        )));
    }
    if !(noise.is_empty() || noise.len() == n * ACTION_DIM) {
        return Err(mismatch(format!(
            "tensor noise: {} values, expected {n} envs × {ACTION_DIM}",
            noise.len()
        )));
    }
    let total: usize = steps.iter().map(|s| s * ACTION_DIM).sum();
    if lengths.len() != n || steps.len() != n || flat.len() != total {
        return Err(mismatch(format!(
            "{n} task ids, {} lengths, {} steps and {} action values (expected Σ steps × {ACTION_DIM} = {total})",
            lengths.len(),
            steps.len(),
            flat.len()
        )));
    }
    let mut actions = Vec::with_capacity(n);
    let mut at = 0;
    for &s in &steps {
        actions.push(flat[at..at + s * ACTION_DIM].to_vec());
        at += s * ACTION_DIM;
    }
    Ok(RunnerState {
        started,
        task_ids,
        lengths,
        steps,
        actions,
        noise,
        lift_heights,
        start_offsets,
    })
}

/// Writes the runner's state into checkpoint folder `dir` when a resume needs it: when an env is
/// in mid-episode, or when episodes are desynchronised (whose first lengths are drawn only once).
pub fn save_runner_into(dir: &Path, runner: &EnvRunner, desync: bool) -> Result<()> {
    let state = runner.state();
    if desync || !state.at_episode_boundary() {
        save_runner_state(&runner_path(dir), state)?;
    }
    Ok(())
}

/// Rebuilds `runner` from checkpoint folder `dir` on the tasks of `set`, when the folder holds a
/// runner state (otherwise the runner stays at an episode boundary, as the checkpoint was taken).
pub fn restore_runner_from(dir: &Path, runner: &mut EnvRunner, set: &TaskSet) -> Result<()> {
    let path = runner_path(dir);
    if !path.exists() {
        return Ok(());
    }
    let state = load_runner_state(&path)?;
    runner
        .restore(state, set)
        .map_err(|e| TrainError::CheckpointMismatch {
            path,
            what: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runner_state_round_trips_bit_exactly_and_bad_files_name_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(RUNNER_FILE);
        let state = RunnerState {
            started: true,
            task_ids: vec![3, 0, 7],
            lengths: vec![200, 13, 200],
            steps: vec![2, 0, 1],
            actions: vec![
                (0..2 * ACTION_DIM).map(|i| i as f32 * -0.01).collect(),
                vec![],
                (0..ACTION_DIM)
                    .map(|i| f32::from_bits(0x3f00_0000 + i as u32))
                    .collect(),
            ],
            noise: vec![],
            lift_heights: vec![],
            start_offsets: vec![],
        };
        // With correlated exploration noise the noise of every env round-trips too, with the
        // lift-target curriculum each env's lift height, and with the training start jitter each
        // env's start offset.
        let noisy = RunnerState {
            noise: (0..3 * ACTION_DIM)
                .map(|i| (i as f32 * 0.7).sin())
                .collect(),
            lift_heights: vec![0.08, 0.1312345, 0.2],
            start_offsets: (0..3)
                .map(|e| std::array::from_fn(|k| (e * 6 + k) as f32 * -0.0013))
                .collect(),
            ..state.clone()
        };
        save_runner_state(&path, &noisy).unwrap();
        assert_eq!(load_runner_state(&path).unwrap(), noisy);
        let wrong = RunnerState {
            lift_heights: vec![0.1],
            ..state.clone()
        };
        save_runner_state(&path, &wrong).unwrap();
        let e = load_runner_state(&path).unwrap_err().to_string();
        assert!(e.contains("lift_heights") && e.contains(RUNNER_FILE), "{e}");
        let wrong = RunnerState {
            start_offsets: vec![[0.01; 6]],
            ..state.clone()
        };
        save_runner_state(&path, &wrong).unwrap();
        let e = load_runner_state(&path).unwrap_err().to_string();
        assert!(
            e.contains("start_offsets") && e.contains(RUNNER_FILE),
            "{e}"
        );
        save_runner_state(&path, &state).unwrap();
        assert_eq!(load_runner_state(&path).unwrap(), state);
        let bytes = std::fs::read(&path).unwrap();
        save_runner_state(&path, &state).unwrap();
        assert_eq!(
            std::fs::read(&path).unwrap(),
            bytes,
            "same state, same bytes"
        );
        std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
        let e = load_runner_state(&path).unwrap_err().to_string();
        assert!(e.contains(RUNNER_FILE), "{e}");
        let mut short = state.clone();
        short.steps[0] = 1;
        save_runner_state(&path, &short).unwrap();
        let e = load_runner_state(&path).unwrap_err().to_string();
        assert!(e.contains("action values"), "{e}");
    }
}
