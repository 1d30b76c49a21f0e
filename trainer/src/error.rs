//! The one error type of `unidex-trainer`.

use std::path::PathBuf;

/// Everything that can go wrong in the trainer. Each variant names the file and, where it applies, the
/// tensor or field involved, so a message alone tells the user what to fix.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// Reading or writing a file failed at the operating-system level.
    #[error("{path}: {source}")]
    Io {
        /// The file being read or written.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A checkpoint file is not a valid safetensors file (truncated, corrupted header, bad offsets).
    #[error("{path}: not a valid checkpoint: {reason}")]
    CorruptCheckpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What the parser reported.
        reason: String,
    },
    /// A checkpoint is readable but does not match what the caller expects (format, version, a missing tensor,
    /// a wrong shape or dtype).
    #[error("{path}: checkpoint does not match: {what}")]
    CheckpointMismatch {
        /// The checkpoint file.
        path: PathBuf,
        /// Which tensor or metadata field differs, and how.
        what: String,
    },
    /// A network was asked to be built with an impossible shape (e.g. a model width not divisible by the
    /// number of attention heads).
    #[error("invalid network configuration: {0}")]
    InvalidNetwork(String),
    /// A configuration file or value is wrong.
    #[error("{source_name}: field `{field}`: {message}")]
    Config {
        /// File (or other source) of the configuration.
        source_name: String,
        /// The field at fault.
        field: String,
        /// What was expected.
        message: String,
    },
    /// The simulator rejected something (a config, an asset, an action).
    #[error(transparent)]
    Sim(#[from] unidex_sim::SimError),
    /// A run folder is not what the command expects (no checkpoint to resume, a run made by another
    /// config, a stage that has not run).
    #[error("{path}: {message}")]
    RunDir {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },
    /// Clustering cannot run on the given input (fewer distinct feature vectors than clusters, a
    /// non-finite feature, fewer categories than clusters, an assignment the method cannot make).
    #[error("clustering: {0}")]
    Cluster(String),
    /// A clustering file (`clusters.json` / `clusters.safetensors`) is unreadable, corrupt or of another
    /// format or version.
    #[error("{path}: not a valid clustering file: {reason}")]
    BadClusterFile {
        /// The clustering file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A demonstration log cannot be used (unreadable, damaged, or without the channels a dataset
    /// needs).
    #[error("{path}: not a usable demonstration: {message}")]
    Demo {
        /// The episode log.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Shapes of inputs do not agree.
    #[error("shape mismatch in {what}: {message}")]
    Shape {
        /// Which computation.
        what: &'static str,
        /// Expected versus got.
        message: String,
    },
}

/// The trainer's result type.
pub type Result<T> = std::result::Result<T, TrainError>;

/// Reads the text file at `path`; an error names it.
pub(crate) fn read_text(path: &std::path::Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })
}
