//! The write-ahead log: one record per accepted batch, appended and fsynced before the
//! call is acknowledged.
//!
//! Record: `len u32 LE | crc32(body) u32 LE | body`, body = `kind u8 | seq u64 LE | payload`
//! (payload: an encoded `EpisodeBatch`; for `Commit`, the policy version as u64 LE).
//!
//! Damage on open: the log is read up to the first record that fails its length, checksum
//! or kind. If no intact record follows it, that is a torn tail (a crash mid-append, never
//! acknowledged, or the last record's pages lost with it): it is cut off with a warning
//! naming the offset and the bytes dropped. If an intact record follows, the damage is in
//! the middle of the log, and cutting there would silently drop acknowledged records: the
//! open fails with an error naming the file and both offsets, for an operator to decide.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::PersistError;

pub const FILE_NAME: &str = "demos.wal";

/// What a record holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordKind {
    /// SubmitDemos (offline demonstrations).
    Demos = 1,
    /// SubmitEpisodes (online episodes), applied at once (async mode, or before any weights).
    Episodes = 2,
    /// SubmitEpisodes in sync mode: acknowledged and durable, held until its version commits.
    StagedEpisodes = 3,
    /// The staged episodes of every policy version up to the payload's were applied (one
    /// batch per version, in canonical order).
    Commit = 4,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    pub kind: RecordKind,
    pub seq: u64,
    pub payload: Vec<u8>,
}

#[derive(Debug)]
pub struct Wal {
    path: PathBuf,
    file: File,
    /// Records appended since the log was last truncated.
    pending: u64,
}

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> PersistError + use<> {
    let path = path.display().to_string();
    move |source| PersistError::Io { what, path, source }
}

impl Wal {
    /// Opens (or creates) the log in `dir` and returns its intact records; a torn tail is
    /// truncated away.
    pub fn open(dir: &Path) -> Result<(Self, Vec<Record>), PersistError> {
        let path = dir.join(FILE_NAME);
        let mut file = OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(&path)
            .map_err(io("open log", &path))?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes)
            .map_err(io("read log", &path))?;
        let (records, good) = parse(&path, &bytes)?;
        if good < bytes.len() {
            tracing::warn!(
                path = %path.display(),
                offset = good,
                dropped = bytes.len() - good,
                intact_records = records.len(),
                "cutting a torn record off the end of the log (an append a crash interrupted)"
            );
            file.set_len(good as u64)
                .map_err(io("truncate log", &path))?;
            file.sync_all().map_err(io("sync log", &path))?;
        }
        file.seek(SeekFrom::End(0)).map_err(io("seek log", &path))?;
        let pending = records.len() as u64;
        Ok((
            Self {
                path,
                file,
                pending,
            },
            records,
        ))
    }

    /// Appends one record and fsyncs it (with every record written before it).
    pub fn append(
        &mut self,
        kind: RecordKind,
        seq: u64,
        payload: &[u8],
    ) -> Result<(), PersistError> {
        self.append_unsynced(kind, seq, payload)?;
        self.file.sync_data().map_err(io("sync log", &self.path))
    }

    /// Appends one record without waiting for the disk: it becomes durable with the next
    /// [`Self::append`] (an fsync covers everything written before it) or truncation. For
    /// records whose loss in a crash is harmless: after a crash the log ends at the last
    /// complete record, a torn tail is dropped (records are only ever appended).
    pub fn append_unsynced(
        &mut self,
        kind: RecordKind,
        seq: u64,
        payload: &[u8],
    ) -> Result<(), PersistError> {
        let mut body = Vec::with_capacity(9 + payload.len());
        body.push(kind as u8);
        body.extend_from_slice(&seq.to_le_bytes());
        body.extend_from_slice(payload);
        let len = u32::try_from(body.len()).map_err(|_| PersistError::Io {
            what: "append to log",
            path: self.path.display().to_string(),
            source: std::io::Error::other("record over 4 GiB"),
        })?;
        let mut record = Vec::with_capacity(8 + body.len());
        record.extend_from_slice(&len.to_le_bytes());
        record.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
        record.extend_from_slice(&body);
        self.file
            .write_all(&record)
            .map_err(io("append to log", &self.path))?;
        self.pending += 1;
        Ok(())
    }

    /// Empties the log (after a snapshot made its records redundant).
    pub fn truncate(&mut self) -> Result<(), PersistError> {
        self.file
            .set_len(0)
            .map_err(io("truncate log", &self.path))?;
        self.file.sync_all().map_err(io("sync log", &self.path))?;
        self.pending = 0;
        Ok(())
    }

    /// Records since the last truncation (a snapshot is worth writing when > 0).
    pub fn pending(&self) -> u64 {
        self.pending
    }
}

/// The intact records of `bytes` and the length of the intact prefix; damage with an
/// intact record after it is an error (`path` labels it).
pub fn parse(path: &Path, bytes: &[u8]) -> Result<(Vec<Record>, usize), PersistError> {
    let mut records = Vec::new();
    let mut at = 0;
    while let Some((record, next)) = record_at(bytes, at) {
        records.push(record);
        at = next;
    }
    if let Some(next) = (at + 1..bytes.len()).find(|&from| record_at(bytes, from).is_some()) {
        return Err(PersistError::Corrupt {
            path: path.display().to_string(),
            reason: format!(
                "the record at byte {at} (after {} intact records) is damaged, but an intact \
                 record follows at byte {next}: refusing to drop acknowledged records \
                 (move the log aside to start from the snapshot alone)",
                records.len()
            ),
        });
    }
    Ok((records, at))
}

/// The intact record starting at byte `at` of `bytes` and the offset after it.
fn record_at(bytes: &[u8], at: usize) -> Option<(Record, usize)> {
    let header = bytes.get(at..at.checked_add(8)?)?;
    let len = u32::from_le_bytes(header[..4].try_into().expect("4 bytes")) as usize;
    let crc = u32::from_le_bytes(header[4..].try_into().expect("4 bytes"));
    // Cheap tests before the checksum (the damage scan tries every offset).
    let end = (at + 8).checked_add(len)?;
    let body = bytes.get(at + 8..end)?;
    if len < 9 {
        return None;
    }
    let kind = match body[0] {
        1 => RecordKind::Demos,
        2 => RecordKind::Episodes,
        3 => RecordKind::StagedEpisodes,
        4 => RecordKind::Commit,
        _ => return None,
    };
    if crc32fast::hash(body) != crc {
        return None;
    }
    let record = Record {
        kind,
        seq: u64::from_le_bytes(body[1..9].try_into().expect("8 bytes")),
        payload: body[9..].to_vec(),
    };
    Some((record, end))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torn_tail_is_cut_and_intact_records_survive() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut wal, records) = Wal::open(dir.path()).unwrap();
            assert!(records.is_empty());
            wal.append(RecordKind::Demos, 0, b"first").unwrap();
            wal.append(RecordKind::Episodes, 1, b"second").unwrap();
        }
        // A crash halfway through a third append.
        let path = dir.path().join(FILE_NAME);
        let mut bytes = std::fs::read(&path).unwrap();
        let intact = bytes.len();
        bytes.extend_from_slice(&[40, 0, 0, 0, 1, 2, 3, 4, 1, 2]);
        std::fs::write(&path, &bytes).unwrap();
        let (mut wal, records) = Wal::open(dir.path()).unwrap();
        assert_eq!(records.len(), 2);
        assert_eq!(records[1].kind, RecordKind::Episodes);
        assert_eq!(records[1].payload, b"second");
        assert_eq!(std::fs::metadata(&path).unwrap().len() as usize, intact);
        wal.append(RecordKind::Demos, 2, b"third").unwrap();
        drop(wal);
        let (_, records) = Wal::open(dir.path()).unwrap();
        assert_eq!(records.iter().map(|r| r.seq).collect::<Vec<_>>(), [0, 1, 2]);
    }

    #[test]
    fn a_flipped_bit_ends_the_log_there() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut wal, _) = Wal::open(dir.path()).unwrap();
            wal.append(RecordKind::Demos, 0, b"aaaa").unwrap();
            wal.append(RecordKind::Demos, 1, b"bbbb").unwrap();
        }
        let path = dir.path().join(FILE_NAME);
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        let (_, records) = Wal::open(dir.path()).unwrap();
        assert_eq!(records.len(), 1);
        assert_eq!(records[0].payload, b"aaaa");
    }
}
