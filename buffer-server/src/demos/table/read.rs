//! Reading the table: BC sampling, the buffer table, accessors and export.

use std::collections::BTreeSet;

use headstart_proto::v1::Episode;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::{DemoStats, DemoTable, StoredEpisode, TableError};
use crate::demos::counts::VisitCounts;

impl DemoTable {
    /// `batch` rows drawn uniformly over all rows, with replacement, from `seed`.
    /// Returns the observations back to back and the actions.
    pub fn sample(&mut self, batch: usize, seed: u64) -> Result<(Vec<u8>, Vec<u8>), TableError> {
        if self.rows == 0 {
            return Err(TableError::Empty);
        }
        let episodes = &self.episodes;
        let ends = self.sampler.get_or_insert_with(|| {
            let mut end = 0;
            episodes
                .iter()
                .map(|(&id, stored)| {
                    end += stored.kept_rows;
                    (end, id)
                })
                .collect()
        });
        let mut rng = Pcg64::seed_from_u64(seed);
        let obs_len = episodes.values().next().map_or(0, |stored| stored.obs_len);
        let mut observations = Vec::with_capacity(batch * obs_len);
        let mut actions = Vec::with_capacity(batch);
        for _ in 0..batch {
            let row = rng.random_range(0..self.rows);
            let at = ends.partition_point(|&(end, _)| end <= row);
            let (end, id) = ends[at];
            let stored = &episodes[&id];
            let step = row - (end - stored.kept_rows);
            stored.obs.copy_row(step, stored.obs_len, &mut observations);
            actions.push(stored.episode.actions[step]);
        }
        Ok((observations, actions))
    }

    pub fn stats(&self) -> DemoStats {
        let episodes = self.episodes.len() as u64;
        let levels: BTreeSet<(&str, u64)> = self
            .episodes
            .values()
            .map(|s| (s.episode.env_id.as_str(), s.episode.level_seed))
            .collect();
        let ratio = |num: f64| {
            if episodes == 0 {
                0.0
            } else {
                num / episodes as f64
            }
        };
        DemoStats {
            episodes,
            rows: self.rows as u64,
            levels: levels.len() as u64,
            mean_return: ratio(self.episodes.values().map(|s| s.ext).sum()),
            mean_length: ratio(self.rows as f64),
            distinct_observations: self.counts.len() as u64,
            obs_bytes_raw: self.obs_bytes_raw as u64,
            obs_bytes_lz4: self.obs_bytes_lz4 as u64,
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn counts(&self) -> &VisitCounts {
        &self.counts
    }

    /// Stored episodes by insertion id.
    pub fn episodes(&self) -> impl Iterator<Item = (u64, &StoredEpisode)> {
        self.episodes.iter().map(|(&id, s)| (id, s))
    }

    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    pub fn batches(&self) -> u64 {
        self.batches
    }

    /// A stored episode as it is held (cut to its kept rows).
    pub fn export(stored: &StoredEpisode) -> Episode {
        let mut episode = stored.episode.clone();
        let kept = stored.kept_rows;
        episode.observations = stored.obs.first_rows(kept, stored.obs_len);
        if kept < stored.profile.steps {
            episode.actions = episode.actions.slice(..kept);
            episode.rewards.truncate(kept);
        }
        episode
    }
}
