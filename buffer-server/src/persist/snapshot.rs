//! Snapshots of the demos table and visit counts: `HSDEMOS1 | len u64 LE | crc32 u32 LE |
//! protobuf body`, written to a temp file, fsynced, renamed over the old one, and the
//! directory fsynced. A crash mid-write leaves only the temp file, which is ignored, so a
//! half-written snapshot is never loaded; a bad checksum on the real file is an error.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use headstart_proto::v1::Episode;
use prost::Message;

use super::PersistError;

pub const FILE_NAME: &str = "demos.snapshot";
const TEMP_NAME: &str = "demos.snapshot.tmp";
const MAGIC: &[u8; 8] = b"HSDEMOS1";

/// One stored episode with its table state.
#[derive(Clone, PartialEq, prost::Message)]
pub struct StoredRecord {
    #[prost(uint64, tag = "1")]
    pub id: u64,
    #[prost(message, optional, tag = "2")]
    pub episode: Option<Episode>,
    #[prost(bool, tag = "3")]
    pub pinned: bool,
    #[prost(bool, tag = "4")]
    pub replica: bool,
    #[prost(uint64, tag = "5")]
    pub kept_rows: u64,
}

/// The whole snapshot.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Snapshot {
    /// Log records with a sequence number below this are already in the snapshot.
    #[prost(uint64, tag = "1")]
    pub next_seq: u64,
    #[prost(uint64, tag = "2")]
    pub next_episode_id: u64,
    #[prost(uint64, tag = "3")]
    pub batches: u64,
    #[prost(message, repeated, tag = "4")]
    pub episodes: Vec<StoredRecord>,
    /// Visit-count keys (observation bytes) in id order, and their counts.
    #[prost(bytes = "vec", repeated, tag = "5")]
    pub count_keys: Vec<Vec<u8>>,
    #[prost(uint64, repeated, tag = "6")]
    pub count_values: Vec<u64>,
    /// The schema fixed by the first accepted data ("" when none yet).
    #[prost(string, tag = "7")]
    pub env_id: String,
    #[prost(uint32, repeated, tag = "8")]
    pub obs_shape: Vec<u32>,
    #[prost(uint32, tag = "9")]
    pub num_actions: u32,
    /// Sync mode: online episodes acknowledged but not yet committed, in arrival order.
    #[prost(message, repeated, tag = "10")]
    pub staged: Vec<Episode>,
    /// Sync mode: the newest committed version (a resend of its episodes is dropped).
    #[prost(uint64, optional, tag = "11")]
    pub committed_through: Option<u64>,
    /// Sync mode: the training-return window the commits filled (`return_mean100`), oldest
    /// first, and how many committed episodes ever entered it.
    #[prost(double, repeated, tag = "12")]
    pub window_returns: Vec<f64>,
    #[prost(uint64, tag = "13")]
    pub window_total: u64,
}

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> PersistError + use<> {
    let path = path.display().to_string();
    move |source| PersistError::Io { what, path, source }
}

/// Writes `snapshot` atomically into `dir`; returns its path and size.
pub fn write(dir: &Path, snapshot: &Snapshot) -> Result<(PathBuf, u64), PersistError> {
    let body = snapshot.encode_to_vec();
    let temp = dir.join(TEMP_NAME);
    let path = dir.join(FILE_NAME);
    let mut file = File::create(&temp).map_err(io("create snapshot", &temp))?;
    let mut header = Vec::with_capacity(20);
    header.extend_from_slice(MAGIC);
    header.extend_from_slice(&(body.len() as u64).to_le_bytes());
    header.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
    file.write_all(&header)
        .map_err(io("write snapshot", &temp))?;
    file.write_all(&body).map_err(io("write snapshot", &temp))?;
    file.sync_all().map_err(io("sync snapshot", &temp))?;
    drop(file);
    std::fs::rename(&temp, &path).map_err(io("rename snapshot", &path))?;
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io("sync data dir", dir))?;
    Ok((path, (header.len() + body.len()) as u64))
}

/// Reads the snapshot in `dir`, if there is one (a leftover temp file is removed).
pub fn read(dir: &Path) -> Result<Option<Snapshot>, PersistError> {
    let temp = dir.join(TEMP_NAME);
    if temp.exists() {
        tracing::warn!(path = %temp.display(), "removing a half-written snapshot");
        std::fs::remove_file(&temp).map_err(io("remove temp snapshot", &temp))?;
    }
    let path = dir.join(FILE_NAME);
    let bytes = match std::fs::read(&path) {
        Ok(bytes) => bytes,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(error) => return Err(io("read snapshot", &path)(error)),
    };
    decode(&path, &bytes).map(Some)
}

/// Checks and decodes the bytes of a snapshot file (`path` labels errors). A snapshot is
/// written whole or not at all, so any damage (truncation, a flipped bit) is refused.
pub fn decode(path: &Path, bytes: &[u8]) -> Result<Snapshot, PersistError> {
    let corrupt = |reason: String| PersistError::Corrupt {
        path: path.display().to_string(),
        reason,
    };
    if bytes.len() < 20 || &bytes[..8] != MAGIC {
        return Err(corrupt(format!(
            "{} bytes without the 20-byte header starting {:?}",
            bytes.len(),
            String::from_utf8_lossy(MAGIC)
        )));
    }
    let len = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
    let crc = u32::from_le_bytes(bytes[16..20].try_into().expect("4 bytes"));
    let body = &bytes[20..];
    if body.len() as u64 != len {
        return Err(corrupt(format!(
            "the header declares a {len}-byte body at byte 20, the file holds {} (truncated?)",
            body.len()
        )));
    }
    if crc32fast::hash(body) != crc {
        return Err(corrupt(format!(
            "checksum mismatch over the {len}-byte body at byte 20"
        )));
    }
    Snapshot::decode(body).map_err(|error| corrupt(format!("body: {error}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_leftover_temp_is_ignored() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(read(dir.path()).unwrap(), None);
        let snapshot = Snapshot {
            next_seq: 7,
            count_keys: vec![vec![1, 2, 3]],
            count_values: vec![4],
            ..Snapshot::default()
        };
        write(dir.path(), &snapshot).unwrap();
        // A crash during the next snapshot leaves a half-written temp file.
        std::fs::write(dir.path().join(TEMP_NAME), b"HSDEMOS1 garbage").unwrap();
        assert_eq!(read(dir.path()).unwrap(), Some(snapshot));
        assert!(!dir.path().join(TEMP_NAME).exists());
    }

    #[test]
    fn a_damaged_snapshot_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            &Snapshot {
                next_seq: 1,
                ..Snapshot::default()
            },
        )
        .unwrap();
        let path = dir.path().join(FILE_NAME);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.truncate(bytes.len() - 1);
        std::fs::write(&path, bytes).unwrap();
        assert!(matches!(
            read(dir.path()),
            Err(PersistError::Corrupt { .. })
        ));
    }
}
