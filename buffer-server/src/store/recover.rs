//! Restart: the newest snapshot, checked, then the log records after it, replayed through
//! the same validator and table checks as a live call. Both files are untrusted input
//! here (a disk can flip bits, an operator can copy the wrong file): anything that does
//! not fit is refused with an error naming the file and the record or episode, never a
//! panic or a table in a state no live call could produce.

use std::path::Path;

use headstart_proto::v1::{Episode, EpisodeBatch};
use prost::Message;

use headstart_proto::window::ReturnWindow;

use super::{Recovery, apply_commit, push_returns};
use crate::config::DemosConfig;
use crate::demos::{DemoTable, Origin};
use crate::persist::PersistError;
use crate::persist::snapshot::{self, Snapshot};
use crate::persist::wal::{self, RecordKind, Wal};
use crate::validate::{Schema, Validator};

/// What [`recover`] rebuilt.
pub(super) struct Recovered {
    pub wal: Wal,
    pub table: DemoTable,
    pub validator: Validator,
    pub next_seq: u64,
    pub staged: Vec<Episode>,
    pub committed_through: Option<u64>,
    pub window: ReturnWindow,
    pub recovery: Recovery,
}

/// Loads the snapshot of `dir` (if any) and replays the log after it.
pub(super) fn recover(
    dir: &Path,
    config: DemosConfig,
    mut validator: Validator,
) -> Result<Recovered, PersistError> {
    let mut recovery = Recovery::default();
    let mut staged = Vec::new();
    let mut committed_through = None;
    let mut window = ReturnWindow::default();
    let (mut table, mut next_seq) = match snapshot::read(dir)? {
        None => (DemoTable::new(config.clone()), 0),
        Some(snap) => {
            check_snapshot(&dir.join(snapshot::FILE_NAME), &snap, &mut validator)?;
            recovery.snapshot_episodes = snap.episodes.len() as u64;
            staged = snap.staged;
            committed_through = snap.committed_through;
            // The window's last `window_returns.len()` entries; `total` counts them all.
            push_returns(&mut window, &snap.window_returns);
            window.total = snap.window_total.max(window.total);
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
    let corrupt = |reason: String| PersistError::Corrupt {
        path: dir.join(wal::FILE_NAME).display().to_string(),
        reason,
    };
    for record in records {
        if record.seq < next_seq {
            continue; // already in the snapshot (crash between rename and truncate)
        }
        if record.kind == RecordKind::Commit {
            let version: [u8; 8] = record.payload[..]
                .try_into()
                .map_err(|_| corrupt(format!("record {}: a commit holds 8 bytes", record.seq)))?;
            let version = u64::from_le_bytes(version);
            let committed = apply_commit(&mut staged, version, &mut table);
            push_returns(&mut window, &committed.returns);
            committed_through = committed_through.max(Some(version));
            next_seq = record.seq + 1;
            recovery.replayed_records += 1;
            continue;
        }
        let batch = EpisodeBatch::decode(&record.payload[..])
            .map_err(|e| corrupt(format!("record {}: {e}", record.seq)))?;
        let origin = match record.kind {
            RecordKind::Demos => Origin::Offline,
            RecordKind::Episodes | RecordKind::StagedEpisodes | RecordKind::Commit => {
                Origin::Online
            }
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
        if record.kind == RecordKind::StagedEpisodes {
            staged.extend(batch.episodes);
        } else {
            table.insert(batch.episodes, origin);
        }
        if let Some(schema) = schema {
            validator.adopt(schema);
        }
        next_seq = record.seq + 1;
        recovery.replayed_records += 1;
    }
    Ok(Recovered {
        wal,
        table,
        validator,
        next_seq,
        staged,
        committed_through,
        window,
        recovery,
    })
}

/// Adopts the snapshot's schema and checks its episodes (stored and staged) as a live call
/// would, so the table is restored only from episodes it could have accepted.
fn check_snapshot(
    path: &Path,
    snap: &Snapshot,
    validator: &mut Validator,
) -> Result<(), PersistError> {
    let corrupt = |reason: String| PersistError::Corrupt {
        path: path.display().to_string(),
        reason,
    };
    if snap.count_keys.len() != snap.count_values.len() {
        return Err(corrupt(format!(
            "{} visit-count keys but {} counts",
            snap.count_keys.len(),
            snap.count_values.len()
        )));
    }
    let mut keys = std::collections::HashSet::with_capacity(snap.count_keys.len());
    if let Some(index) = snap
        .count_keys
        .iter()
        .position(|key| !keys.insert(&key[..]))
    {
        return Err(corrupt(format!(
            "visit-count key {index} repeats an earlier one"
        )));
    }
    if !snap.env_id.is_empty() {
        // The schema a live table adopted passed the same shape check as a call's.
        if snap.obs_shape.is_empty() || snap.obs_shape.contains(&0) {
            return Err(corrupt(format!(
                "obs_shape {:?} must be non-empty with no zero dimension",
                snap.obs_shape
            )));
        }
        validator.adopt(Schema {
            env_id: snap.env_id.clone(),
            obs_shape: snap.obs_shape.clone(),
            num_actions: snap.num_actions,
        });
    }
    // One candidate schema across stored and staged episodes, as across one call's.
    let mut candidate = None;
    let mut ids = std::collections::HashSet::with_capacity(snap.episodes.len());
    for (index, record) in snap.episodes.iter().enumerate() {
        let episode = record.episode.as_ref().ok_or_else(|| {
            corrupt(format!(
                "stored episode {index} (id {}) is empty",
                record.id
            ))
        })?;
        // Ids are handed out from `next_episode_id` upwards, once each.
        if record.id >= snap.next_episode_id {
            return Err(corrupt(format!(
                "stored episode {index} has id {}, not below next_episode_id {}",
                record.id, snap.next_episode_id
            )));
        }
        if !ids.insert(record.id) {
            return Err(corrupt(format!(
                "stored episode {index} repeats id {}",
                record.id
            )));
        }
        // Row truncation keeps at least one row of an episode, never more than it has.
        let steps = episode.actions.len() as u64;
        if record.kept_rows == 0 || record.kept_rows > steps {
            return Err(corrupt(format!(
                "stored episode {index} (id {}) keeps {} rows of {steps}",
                record.id, record.kept_rows
            )));
        }
        validator
            .check_episode(index, episode, &mut candidate)
            .map_err(|e| corrupt(format!("stored episodes (id {}): {e}", record.id)))?;
    }
    for (index, episode) in snap.staged.iter().enumerate() {
        validator
            .check_episode(index, episode, &mut candidate)
            .map_err(|e| corrupt(format!("staged episodes: {e}")))?;
    }
    if let Some(schema) = candidate {
        validator.adopt(schema);
    }
    Ok(())
}
