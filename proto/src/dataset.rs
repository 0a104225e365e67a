//! Demonstration datasets: one safetensors file per dataset (columns `obs`, `actions`,
//! `rewards`, `episode_lengths`, `level_seeds`, `returns` plus `__metadata__`), with a
//! streaming writer and reader, the paper's buffer table, and the paper's `.npy` ranking
//! buffers as an import/export format. Layout and a Python snippet: `docs/datasets.md`.

mod error;
mod layout;
mod metadata;
pub mod npy;
pub mod paper_buffer;
mod reader;
mod stats;
mod writer;

pub use error::{DatasetError, Result};
pub use layout::{COLUMNS, Column, Dtype};
pub use metadata::{DatasetMetadata, DatasetSource, FORMAT_NAME, FORMAT_VERSION};
pub use reader::{DatasetReader, Episode, ListedLevelError};
pub use stats::{DatasetStats, HISTOGRAM_BINS, LengthBin, compute_stats};
pub use writer::{DatasetWriter, EpisodeRef, WrittenDataset, episode_return};
