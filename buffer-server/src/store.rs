//! The durable demos table: validation, the write-ahead log and the table, applied in
//! that order under one writer lock, so the log order is the apply order and a rejected
//! call changes nothing.
//!
//! Every accepted batch (demos and online episodes alike: both move the table and the
//! visit counts) is fsynced to the log before the call returns; the table is then a pure
//! function of (snapshot, log), so a restart rebuilds exactly what was acknowledged.
//! The methods block (file I/O): call them from `spawn_blocking`.
//!
//! Sync runs stage online episodes ([`DemoStore::stage`]: logged and acknowledged, not yet
//! in the table) and commit each policy version's episodes as one batch in canonical order
//! ([`DemoStore::commit_through`], logged as a `Commit` record), so the table does not
//! depend on which actor's call arrived first; replay and snapshots keep what is staged.
//! An actor sends one batch per version, and sends it again after a reconnect or a
//! restart (it cannot tell whether the first reached the log): staging drops episodes of
//! an (actor, version) already staged or of a version already committed, so a resend
//! changes nothing and is acknowledged as the first was.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use headstart_proto::v1::{Episode, EpisodeBatch};
use headstart_proto::window::ReturnWindow;
use prost::Message;

use crate::config::DemosConfig;
use crate::demos::{DemoStats, DemoTable, InsertOutcome, Origin, canonical_order, score};
use crate::error::Error;
use crate::persist::PersistError;
use crate::persist::snapshot::{self, Snapshot, StoredRecord};
use crate::persist::wal::{RecordKind, Wal};
use crate::validate::{Schema, Validator};

mod recover;

/// Held by writers: the log, the next sequence number and the staged online episodes.
#[derive(Debug)]
struct Writer {
    wal: Wal,
    next_seq: u64,
    /// Sync mode: acknowledged online episodes not yet in the table, in arrival order.
    staged: Vec<Episode>,
    /// Sync mode: the newest version whose staged episodes were committed.
    committed_through: Option<u64>,
    /// Sync mode: the training-return window the commits filled, kept with the table so a
    /// restarted server reports the `return_mean100` of a server that never stopped.
    window: ReturnWindow,
}

impl Writer {
    /// Appends one record under the next sequence number (durable on return).
    fn log(&mut self, kind: RecordKind, payload: &[u8]) -> Result<(), PersistError> {
        self.wal.append(kind, self.next_seq, payload)?;
        self.next_seq += 1;
        Ok(())
    }

    /// Appends one record under the next sequence number, durable with the next [`Self::log`].
    fn log_unsynced(&mut self, kind: RecordKind, payload: &[u8]) -> Result<(), PersistError> {
        self.wal.append_unsynced(kind, self.next_seq, payload)?;
        self.next_seq += 1;
        Ok(())
    }
}

/// What a commit applied.
#[derive(Debug, Default)]
pub struct Committed {
    pub outcome: InsertOutcome,
    /// The committed episodes' returns, in the order they entered the table (so a sync
    /// run's recent-returns window does not depend on which actor's episodes came first).
    pub returns: Vec<f64>,
}

/// Moves the staged episodes of versions `..= version` into `table`: one insertion per
/// policy version, oldest first, each in [`canonical_order`].
pub(crate) fn apply_commit(
    staged: &mut Vec<Episode>,
    version: u64,
    table: &mut DemoTable,
) -> Committed {
    let mut by_version: BTreeMap<u64, Vec<Episode>> = BTreeMap::new();
    let mut kept = Vec::new();
    for episode in staged.drain(..) {
        if episode.policy_version <= version {
            by_version
                .entry(episode.policy_version)
                .or_default()
                .push(episode);
        } else {
            kept.push(episode);
        }
    }
    *staged = kept;
    let mut committed = Committed::default();
    for (_, mut episodes) in by_version {
        canonical_order(&mut episodes);
        committed
            .returns
            .extend(episodes.iter().map(|e| score::extrinsic(&e.rewards)));
        let outcome = table.insert(episodes, Origin::Online);
        let total = &mut committed.outcome;
        total.episodes += outcome.episodes;
        total.rows += outcome.rows;
        total.evicted += outcome.evicted;
        total.replicas += outcome.replicas;
        total.rescored += outcome.rescored;
    }
    committed
}

/// Adds committed episodes' returns to `window`, as the service's window takes them
/// (every task here rewards only success, so a positive return is a success).
pub(crate) fn push_returns(window: &mut ReturnWindow, returns: &[f64]) {
    for &r in returns {
        window.push(r, r > 0.0);
    }
}

/// `episodes` less those a resend repeats: of an (actor, version) already staged, or of a
/// version already committed.
fn drop_resent(writer: &Writer, mut episodes: Vec<Episode>) -> Vec<Episode> {
    let staged: std::collections::BTreeSet<(u32, u64)> = writer
        .staged
        .iter()
        .map(|e| (e.actor_id, e.policy_version))
        .collect();
    let before = episodes.len();
    episodes.retain(|e| {
        writer
            .committed_through
            .is_none_or(|through| e.policy_version > through)
            && !staged.contains(&(e.actor_id, e.policy_version))
    });
    let dropped = before - episodes.len();
    if dropped > 0 {
        metrics::counter!("headstart_staged_episodes_resent_total").increment(dropped as u64);
        tracing::debug!(dropped, "dropped resent online episodes");
    }
    episodes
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
        let recover::Recovered {
            wal,
            table,
            validator,
            next_seq,
            staged,
            committed_through,
            window,
            recovery,
        } = recover::recover(dir, config, validator)?;
        let store = Self {
            dir: dir.to_owned(),
            writer: Mutex::new(Writer {
                wal,
                next_seq,
                staged,
                committed_through,
                window,
            }),
            table: Mutex::new(table),
            validator: Mutex::new(validator),
        };
        store.publish_gauges();
        Ok((store, recovery))
    }

    /// Everything that can refuse `episodes` before they are logged: the wire schema (a
    /// first batch's schema, to adopt once logged) and the table's own checks.
    fn check(&self, episodes: &[Episode], origin: Origin) -> Result<Option<Schema>, Error> {
        let schema = self
            .validator
            .lock()
            .expect("validator lock")
            .check_episodes(episodes)?;
        self.table
            .lock()
            .expect("table lock")
            .check(episodes, origin)?;
        Ok(schema)
    }

    /// Validates `episodes` as one call, logs them durably, then applies them.
    pub fn submit(&self, episodes: Vec<Episode>, origin: Origin) -> Result<InsertOutcome, Error> {
        let mut writer = self.writer.lock().expect("writer lock");
        let schema = self.check(&episodes, origin)?;
        let kind = match origin {
            Origin::Offline => RecordKind::Demos,
            Origin::Online => RecordKind::Episodes,
        };
        let batch = EpisodeBatch { episodes };
        writer.log(kind, &batch.encode_to_vec())?;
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

    /// Sync mode: validates `episodes` (online, one call) and logs them durably, but holds
    /// them out of the table until [`Self::commit_through`] their policy version.
    /// Episodes of an (actor, version) staged already, or of a committed version, are a
    /// resend: dropped (the outcome counts only what was staged now).
    pub fn stage(&self, episodes: Vec<Episode>) -> Result<InsertOutcome, Error> {
        let mut writer = self.writer.lock().expect("writer lock");
        let schema = self.check(&episodes, Origin::Online)?;
        let episodes = drop_resent(&writer, episodes);
        if episodes.is_empty() {
            return Ok(InsertOutcome::default());
        }
        let batch = EpisodeBatch { episodes };
        writer.log(RecordKind::StagedEpisodes, &batch.encode_to_vec())?;
        let outcome = InsertOutcome {
            episodes: batch.episodes.len() as u64,
            rows: batch.episodes.iter().map(|e| e.actions.len() as u64).sum(),
            ..InsertOutcome::default()
        };
        writer.staged.extend(batch.episodes);
        if let Some(schema) = schema {
            self.validator.lock().expect("validator lock").adopt(schema);
        }
        Ok(outcome)
    }

    /// Applies the staged episodes of every policy version up to `version` (one batch per
    /// version, in canonical order), logging the commit first; nothing when none is staged.
    pub fn commit_through(&self, version: u64) -> Result<Committed, Error> {
        let mut writer = self.writer.lock().expect("writer lock");
        if !writer.staged.iter().any(|e| e.policy_version <= version) {
            return Ok(Committed::default());
        }
        // Not fsynced: the commit is on the learner's critical path (NextRollout answers
        // after it), and losing it in a crash loses nothing acknowledged. The episodes it
        // commits are durable as staged records, a restart replays them as staged, and the
        // next commit applies them in the same canonical per-version order.
        writer.log_unsynced(RecordKind::Commit, &version.to_le_bytes())?;
        writer.committed_through = writer.committed_through.max(Some(version));
        let committed = apply_commit(
            &mut writer.staged,
            version,
            &mut self.table.lock().expect("table lock"),
        );
        push_returns(&mut writer.window, &committed.returns);
        drop(writer);
        let outcome = &committed.outcome;
        metrics::counter!("headstart_demos_inserted_episodes_total", "source" => "online")
            .increment(outcome.episodes);
        metrics::counter!("headstart_demos_inserted_rows_total", "source" => "online")
            .increment(outcome.rows);
        metrics::counter!("headstart_demos_evicted_episodes_total").increment(outcome.evicted);
        metrics::counter!("headstart_demos_rescored_episodes_total").increment(outcome.rescored);
        self.publish_gauges();
        Ok(committed)
    }

    /// Sync mode: episodes were staged or committed here (a version cycle ran, before a
    /// restart too).
    pub fn has_version_cycle(&self) -> bool {
        let writer = self.writer.lock().expect("writer lock");
        writer.committed_through.is_some() || !writer.staged.is_empty()
    }

    /// Sync mode: the training-return window the commits filled (restored on restart).
    pub fn committed_window(&self) -> ReturnWindow {
        self.writer.lock().expect("writer lock").window.clone()
    }

    /// Online episodes acknowledged but not yet committed.
    pub fn staged_episodes(&self) -> usize {
        self.writer.lock().expect("writer lock").staged.len()
    }

    fn publish_gauges(&self) {
        let stats = self.stats();
        metrics::gauge!("headstart_demo_episodes").set(stats.episodes as f64);
        metrics::gauge!("headstart_demo_rows").set(stats.rows as f64);
        metrics::gauge!("headstart_visit_counts_distinct").set(stats.distinct_observations as f64);
        metrics::gauge!("headstart_demo_obs_bytes", "form" => "raw")
            .set(stats.obs_bytes_raw as f64);
        metrics::gauge!("headstart_demo_obs_bytes", "form" => "lz4")
            .set(stats.obs_bytes_lz4 as f64);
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

    /// The data directory (the shm uplink keeps its ledger next to the log).
    pub fn dir(&self) -> &Path {
        &self.dir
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
                        episode: Some(s.whole()),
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
                staged: writer.staged.clone(),
                committed_through: writer.committed_through,
                window_returns: writer.window.returns().collect(),
                window_total: writer.window.total,
            }
        });
        let written = snapshot::write(&self.dir, &snap)?;
        writer.wal.truncate()?;
        metrics::counter!("headstart_snapshots_total").increment(1);
        Ok(written)
    }
}
