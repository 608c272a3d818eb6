//! Errors of the model and the inference API: one line naming what and where.

use std::path::PathBuf;

/// What went wrong loading, saving or running the model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The configuration JSON is missing, unreadable or not a model configuration.
    #[error("{path}: not a model configuration: {message}")]
    Config {
        /// The JSON file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The configuration's sizes do not make a network.
    #[error("{0}")]
    InvalidConfig(String),
    /// The weights file is unreadable or does not fit the configuration.
    #[error("{path}: weights do not fit the configuration `{config}`: {message}")]
    WeightsMismatch {
        /// The `.bpk` file.
        path: PathBuf,
        /// The configuration name.
        config: String,
        /// The first mismatch (tensor name and shapes) or the read error.
        message: String,
    },
    /// The weights load but cannot be a trained network: a parameter is NaN, infinite or past
    /// [`crate::model::training::MAX_ABS_WEIGHT`] (a corrupt file).
    #[error("{path}: implausible weights: {message}")]
    ImplausibleWeights {
        /// The `.bpk` file.
        path: PathBuf,
        /// What was found.
        message: String,
    },
    /// The weights could not be written.
    #[error("{path}: cannot save weights: {message}")]
    Save {
        /// The `.bpk` file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// An input cloud is unusable (empty, non-finite, mismatched).
    #[error("bad input: {0}")]
    BadInput(String),
}
