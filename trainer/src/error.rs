//! The one error type of `unidex-trainer`.

/// Every failure the trainer reports; each names the file or field at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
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
    /// Shapes of inputs do not agree.
    #[error("shape mismatch in {what}: {message}")]
    Shape {
        /// Which computation.
        what: &'static str,
        /// Expected versus got.
        message: String,
    },
}

/// `Result` with [`TrainError`].
pub type Result<T> = std::result::Result<T, TrainError>;
