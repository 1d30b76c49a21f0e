//! The one error type of `unidex-sim`.

use std::path::PathBuf;

/// Every failure the simulation crate reports. Each variant names the file
/// (or config source) and the element or field at fault, and what was expected.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The URDF text could not be parsed at all.
    #[error("{path}: not a valid URDF document: {message}")]
    UrdfParse { path: PathBuf, message: String },
    /// The URDF parsed, but one element is wrong or unsupported.
    #[error("{path}: {element}: {message}")]
    Urdf {
        path: PathBuf,
        element: String,
        message: String,
    },
    /// A configuration file or value is wrong.
    #[error("{source_name}: field `{field}`: {message}")]
    Config {
        source_name: String,
        field: String,
        message: String,
    },
    /// An object mesh or object-library input is wrong.
    #[error("{path}: {message}")]
    Mesh { path: PathBuf, message: String },
    /// An MCAP episode log is unreadable, truncated or inconsistent.
    #[error("{path}: {message} ({complete_steps} complete steps could be read)")]
    Mcap {
        path: PathBuf,
        message: String,
        complete_steps: usize,
    },
    /// A replayed episode diverged from its recording.
    #[error("{path}: replay diverged at step {step}: {message}")]
    ReplayDiverged {
        path: PathBuf,
        step: usize,
        message: String,
    },
    /// An input to the environment is malformed (wrong length, non-finite, ...).
    #[error("invalid input `{what}`: {message}")]
    InvalidInput { what: String, message: String },
    /// The object library reported an error.
    #[error(transparent)]
    Object(#[from] crate::objects::ObjectError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// `Result` with [`SimError`].
pub type Result<T> = std::result::Result<T, SimError>;

impl SimError {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SimError::Io {
            path: path.into(),
            source,
        }
    }
}

/// Checks an action: `dim` values, all finite; the error names the entry at fault.
pub(crate) fn check_action(action: &[f32], dim: usize) -> Result<()> {
    if action.len() != dim {
        return Err(SimError::InvalidInput {
            what: "action".into(),
            message: format!("expected {dim} values, got {}", action.len()),
        });
    }
    if let Some(i) = action.iter().position(|a| !a.is_finite()) {
        return Err(SimError::InvalidInput {
            what: format!("action[{i}]"),
            message: "must be finite".into(),
        });
    }
    Ok(())
}
