//! Durability: a write-ahead log of every accepted episode batch (fsync before the reply)
//! and atomic snapshots of the demos table + visit counts (temp file, fsync, rename, fsync
//! of the directory). Restart = newest snapshot + the log records after it.

pub mod snapshot;
pub mod wal;

/// Failures reading or writing the data directory.
#[derive(Debug, thiserror::Error)]
pub enum PersistError {
    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is corrupt: {reason}")]
    Corrupt { path: String, reason: String },
}
