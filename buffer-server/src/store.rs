//! The durable demos table: validation, the write-ahead log and the table, applied in
//! that order under one writer lock, so the log order is the apply order and a rejected
//! call changes nothing.
//!
//! Every accepted batch (demos and online episodes alike: both move the table and the
//! visit counts) is fsynced to the log before the call returns; the table is then a pure
//! function of (snapshot, log), so a restart rebuilds exactly what was acknowledged.
//! The methods block (file I/O): call them from `spawn_blocking`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use headstart_proto::v1::{Episode, EpisodeBatch};
use prost::Message;

use crate::config::DemosConfig;
use crate::demos::{DemoStats, DemoTable, InsertOutcome, Origin, TableError};
use crate::persist::PersistError;
use crate::persist::snapshot::{self, Snapshot, StoredRecord};
use crate::persist::wal::{RecordKind, Wal};
use crate::validate::{Schema, ValidationError, Validator};

/// Why a submission was not applied.
#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    #[error(transparent)]
    Invalid(#[from] ValidationError),
    #[error(transparent)]
    Table(#[from] TableError),
    #[error(transparent)]
    Persist(#[from] PersistError),
}

/// Held by writers: the log and the next sequence number.
#[derive(Debug)]
struct Writer {
    wal: Wal,
    next_seq: u64,
}

#[derive(Debug)]
pub struct DemoStore {
    dir: PathBuf,
    writer: Mutex<Writer>,
    table: Mutex<DemoTable>,
    validator: Mutex<Validator>,
}

/// What a restart found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Recovery {
    pub snapshot_episodes: u64,
    pub replayed_records: u64,
}

impl DemoStore {
    /// Opens `dir` (created if missing): loads the snapshot, replays the log after it.
    pub fn open(
        dir: &Path,
        config: DemosConfig,
        validator: Validator,
    ) -> Result<(Self, Recovery), PersistError> {
        std::fs::create_dir_all(dir).map_err(|source| PersistError::Io {
            what: "create data dir",
            path: dir.display().to_string(),
            source,
        })?;
        let mut validator = validator;
        let mut recovery = Recovery::default();
        let (mut table, mut next_seq) = match snapshot::read(dir)? {
            None => (DemoTable::new(config.clone()), 0),
            Some(snap) => {
                if !snap.env_id.is_empty() {
                    validator.adopt(Schema {
                        env_id: snap.env_id.clone(),
                        obs_shape: snap.obs_shape.clone(),
                        num_actions: snap.num_actions,
                    });
                }
                recovery.snapshot_episodes = snap.episodes.len() as u64;
                let table = DemoTable::restore(
                    config.clone(),
                    snap.count_keys.into_iter().zip(snap.count_values),
                    snap.episodes.into_iter().map(|r| {
                        (
                            r.id,
                            r.episode.unwrap_or_default(),
                            r.pinned,
                            r.replica,
                            r.kept_rows as usize,
                        )
                    }),
                    snap.next_episode_id,
                    snap.batches,
                );
                (table, snap.next_seq)
            }
        };
        let (wal, records) = Wal::open(dir)?;
        for record in records {
            if record.seq < next_seq {
                continue; // already in the snapshot (crash between rename and truncate)
            }
            let corrupt = |reason: String| PersistError::Corrupt {
                path: dir
                    .join(crate::persist::wal::FILE_NAME)
                    .display()
                    .to_string(),
                reason,
            };
            let batch = EpisodeBatch::decode(&record.payload[..])
                .map_err(|e| corrupt(format!("record {}: {e}", record.seq)))?;
            let origin = match record.kind {
                RecordKind::Demos => Origin::Offline,
                RecordKind::Episodes => Origin::Online,
            };
            let schema = validator
                .check_episodes(&batch.episodes)
                .map_err(|e| corrupt(format!("record {}: {e}", record.seq)))?;
            table.check(&batch.episodes, origin).map_err(|e| {
                corrupt(format!(
                    "record {} no longer fits the configured table: {e}",
                    record.seq
                ))
            })?;
            table.insert(batch.episodes, origin);
            if let Some(schema) = schema {
                validator.adopt(schema);
            }
            next_seq = record.seq + 1;
            recovery.replayed_records += 1;
        }
        let store = Self {
            dir: dir.to_owned(),
            writer: Mutex::new(Writer { wal, next_seq }),
            table: Mutex::new(table),
            validator: Mutex::new(validator),
        };
        store.publish_gauges();
        Ok((store, recovery))
    }

    /// Validates `episodes` as one call, logs them durably, then applies them.
    pub fn submit(
        &self,
        episodes: Vec<Episode>,
        origin: Origin,
    ) -> Result<InsertOutcome, SubmitError> {
        let mut writer = self.writer.lock().expect("writer lock");
        let schema = self
            .validator
            .lock()
            .expect("validator lock")
            .check_episodes(&episodes)?;
        self.table
            .lock()
            .expect("table lock")
            .check(&episodes, origin)?;
        let kind = match origin {
            Origin::Offline => RecordKind::Demos,
            Origin::Online => RecordKind::Episodes,
        };
        let seq = writer.next_seq;
        let batch = EpisodeBatch { episodes };
        writer.wal.append(kind, seq, &batch.encode_to_vec())?;
        writer.next_seq += 1;
        let outcome = self
            .table
            .lock()
            .expect("table lock")
            .insert(batch.episodes, origin);
        if let Some(schema) = schema {
            self.validator.lock().expect("validator lock").adopt(schema);
        }
        drop(writer);
        let table_label = match origin {
            Origin::Offline => "demos",
            Origin::Online => "online",
        };
        metrics::counter!("headstart_demos_inserted_episodes_total", "source" => table_label)
            .increment(outcome.episodes);
        metrics::counter!("headstart_demos_inserted_rows_total", "source" => table_label)
            .increment(outcome.rows);
        metrics::counter!("headstart_demos_evicted_episodes_total").increment(outcome.evicted);
        metrics::counter!("headstart_demos_rescored_episodes_total").increment(outcome.rescored);
        self.publish_gauges();
        Ok(outcome)
    }

    fn publish_gauges(&self) {
        let stats = self.stats();
        metrics::gauge!("headstart_demos_episodes").set(stats.episodes as f64);
        metrics::gauge!("headstart_demos_rows").set(stats.rows as f64);
        metrics::gauge!("headstart_visit_counts_distinct").set(stats.distinct_observations as f64);
    }

    /// Runs `f` with the validator (rollout checks share the schema).
    pub fn with_validator<T>(&self, f: impl FnOnce(&mut Validator) -> T) -> T {
        f(&mut self.validator.lock().expect("validator lock"))
    }

    pub fn validator(&self) -> Validator {
        self.validator.lock().expect("validator lock").clone()
    }

    pub fn with_table<T>(&self, f: impl FnOnce(&mut DemoTable) -> T) -> T {
        f(&mut self.table.lock().expect("table lock"))
    }

    pub fn stats(&self) -> DemoStats {
        self.with_table(|t| t.stats())
    }

    /// True when something was accepted since the last snapshot.
    pub fn dirty(&self) -> bool {
        self.writer.lock().expect("writer lock").wal.pending() > 0
    }

    /// Writes a snapshot atomically, then empties the log.
    pub fn snapshot(&self) -> Result<(PathBuf, u64), PersistError> {
        let mut writer = self.writer.lock().expect("writer lock");
        let schema = self
            .validator
            .lock()
            .expect("validator lock")
            .schema()
            .cloned();
        // Writers are held off by `writer`; the table lock is only needed while copying.
        let snap = self.with_table(|table| {
            let (count_keys, count_values) = table
                .counts()
                .entries()
                .map(|(k, c)| (k.to_vec(), c))
                .unzip();
            Snapshot {
                next_seq: writer.next_seq,
                next_episode_id: table.next_id(),
                batches: table.batches(),
                episodes: table
                    .episodes()
                    .map(|(id, s)| StoredRecord {
                        id,
                        episode: Some(s.episode.clone()),
                        pinned: s.pinned,
                        replica: s.replica,
                        kept_rows: s.kept_rows as u64,
                    })
                    .collect(),
                count_keys,
                count_values,
                env_id: schema
                    .as_ref()
                    .map(|s| s.env_id.clone())
                    .unwrap_or_default(),
                obs_shape: schema
                    .as_ref()
                    .map(|s| s.obs_shape.clone())
                    .unwrap_or_default(),
                num_actions: schema.as_ref().map_or(0, |s| s.num_actions),
            }
        });
        let written = snapshot::write(&self.dir, &snap)?;
        writer.wal.truncate()?;
        metrics::counter!("headstart_snapshots_total").increment(1);
        Ok(written)
    }
}
