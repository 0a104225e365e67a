//! Errors of the dataset layer. Every variant names the file, so a user holding several
//! datasets knows which one is bad and why.

use std::path::PathBuf;

/// What went wrong reading, writing, importing or exporting a demonstration dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: file is truncated: {detail}")]
    Truncated { path: PathBuf, detail: String },
    #[error("{path}: not a valid safetensors header: {detail}")]
    BadHeader { path: PathBuf, detail: String },
    #[error("{path}: bad dataset metadata: {detail}")]
    BadMetadata { path: PathBuf, detail: String },
    #[error(
        "{path}: unsupported dataset format version {found:?} (this build reads version {supported})"
    )]
    UnsupportedVersion {
        path: PathBuf,
        found: String,
        supported: u32,
    },
    #[error("{path}: tensor {tensor:?}: {detail}")]
    BadTensor {
        path: PathBuf,
        tensor: String,
        detail: String,
    },
    #[error("{path}: inconsistent dataset: {detail}")]
    Inconsistent { path: PathBuf, detail: String },
    #[error("{path}: invalid episode {index}: {detail}")]
    BadEpisode {
        path: PathBuf,
        index: usize,
        detail: String,
    },
    #[error(
        "{path}: episode index {index} is out of range (the dataset has {num_episodes} episodes)"
    )]
    EpisodeOutOfRange {
        path: PathBuf,
        index: usize,
        num_episodes: usize,
    },
    #[error("{path}: not a valid .npy file: {detail}")]
    BadNpy { path: PathBuf, detail: String },
    #[error("{path}: not a paper ranking buffer: {detail}")]
    BadPaperBuffer { path: PathBuf, detail: String },
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }
}

/// `Result` with [`DatasetError`].
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
