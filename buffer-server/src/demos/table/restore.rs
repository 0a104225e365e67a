//! Rebuilding a table from a snapshot, and the invariant check the tests use.

use headstart_proto::v1::Episode;

use super::DemoTable;
use crate::config::{DemosConfig, Rank};
use crate::demos::score;

impl DemoTable {
    /// Rebuilds a table from a snapshot: the visit counts in id order, then the stored
    /// episodes with their ids, flags and kept rows; scores are recomputed from the counts.
    pub fn restore(
        config: DemosConfig,
        counts: impl IntoIterator<Item = (Vec<u8>, u64)>,
        stored: impl IntoIterator<Item = (u64, Episode, bool, bool, usize)>,
        next_id: u64,
        batches: u64,
    ) -> Self {
        let mut table = Self::new(config);
        // Without S_local and S_global nothing reads the counts (`counts_observations`):
        // a snapshot's counts are then left out, as the table would not have kept them.
        if table.counts_observations() {
            for (key, count) in counts {
                let id = table.counts.intern(&key);
                table.counts.add(id, count);
            }
        }
        for (id, episode, pinned, replica, kept_rows) in stored {
            let steps = episode.actions.len();
            let profile = table.profile_of(&episode.observations, steps);
            table.next_id = id;
            let id = table.store(episode, profile, pinned, replica);
            let stored = table.episodes.get_mut(&id).expect("just stored");
            let cut = steps - kept_rows.min(steps);
            stored.kept_rows -= cut;
            table.rows -= cut;
            if pinned {
                table.pinned_rows -= cut;
            }
            table.rescore(id);
            if !pinned && table.config.rank == Rank::OnePerLevel {
                let stored = &table.episodes[&id];
                let level = (stored.episode.env_id.clone(), stored.episode.level_seed);
                table.level_best.insert(level, id);
            }
        }
        table.next_id = next_id;
        table.batches = batches;
        // A smaller capacity than the snapshot was written with takes effect now.
        if table.config.rank != Rank::OnePerLevel {
            table.evict_to_capacity();
        }
        table
    }

    /// Checks the internal invariants (for tests): row totals, rank index, inverted index,
    /// capacity.
    pub fn check_invariants(&self) -> Result<(), String> {
        let rows: usize = self.episodes.values().map(|s| s.kept_rows).sum();
        if rows != self.rows {
            return Err(format!("rows {} but episodes hold {rows}", self.rows));
        }
        let pinned: usize = self
            .episodes
            .values()
            .filter(|s| s.pinned)
            .map(|s| s.kept_rows)
            .sum();
        if pinned != self.pinned_rows {
            return Err(format!("pinned rows {} but {pinned}", self.pinned_rows));
        }
        if self.config.rank != Rank::OnePerLevel && self.rows > self.config.capacity {
            return Err(format!(
                "{} rows over capacity {}",
                self.rows, self.config.capacity
            ));
        }
        let unpinned = self.episodes.values().filter(|s| !s.pinned).count();
        if unpinned != self.rank.len() {
            return Err(format!(
                "{unpinned} unpinned but {} ranked",
                self.rank.len()
            ));
        }
        for (&id, stored) in &self.episodes {
            if !stored.pinned && !self.rank.contains(&self.key(id, stored)) {
                return Err(format!("episode {id} ranked under a stale key"));
            }
            let exact = score::global(&stored.profile, &self.counts);
            if exact != stored.global {
                return Err(format!("episode {id} has a stale S_global"));
            }
            for &(obs, _) in &stored.profile.distinct {
                if !self.by_obs[obs as usize].contains(&id) {
                    return Err(format!("episode {id} missing from the inverted index"));
                }
            }
        }
        Ok(())
    }
}
