//! The table itself. Episodes are stored whole (their rows stay together and in time
//! order); the rank index orders the evictable ones by (score, insertion id).
//!
//! Scores are refreshed incrementally and exactly. The paper's code recomputes S_global of
//! *every* stored episode after each insertion, with counts that already include the new
//! episodes (docs/METHOD.md 1.1: the counter is updated for every finished episode, then
//! `get_bonus` / `sort_and_drop` rescore the whole buffer). A stored episode's S_global
//! only changes when the count of one of its own observations changes, so an inverted
//! index (observation id -> stored episodes holding it) names exactly the episodes to
//! rescore, each recomputed from scratch (no drift), and only their rank keys move.

mod held_obs;
mod read;
mod restore;

use std::collections::{BTreeMap, BTreeSet, HashMap};

use headstart_proto::v1::Episode;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::counts::{ObsId, VisitCounts};
use super::rank::{RankKey, TotalF64};
use super::score::{self, ObsProfile, Weights};
use crate::config::{DemosConfig, Fill, OfflinePolicy, Rank, TieBreak};
pub use held_obs::HeldObs;

/// The paper's longevity penalty per later insertion (`TieBreak::Longevity`).
const LONGEVITY_WEIGHT: f64 = 1e-10;

/// Where a batch of episodes came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// Finished episodes of the actors (SubmitEpisodes).
    Online,
    /// Offline demonstrations (SubmitDemos): pinned or ranked, maybe replicated.
    Offline,
}

/// One episode in the table.
#[derive(Debug, Clone)]
pub struct StoredEpisode {
    /// Everything but the observations (`episode.observations` is empty: they are in
    /// `obs`; [`DemoTable::export`] and [`StoredEpisode::whole`] put them back).
    pub episode: Episode,
    pub obs: HeldObs,
    /// Bytes per observation.
    pub obs_len: usize,
    pub profile: ObsProfile,
    pub ext: f64,
    pub local: f64,
    pub global: f64,
    pub score: f64,
    pub pinned: bool,
    /// Rows still held: the whole length, or fewer after a row-level truncation.
    pub kept_rows: usize,
    /// A copy made by the "filled to capacity" replication (not counted in visit counts).
    pub replica: bool,
}

impl StoredEpisode {
    /// The episode as it was inserted: every step, the rows cut off by truncation included
    /// (what snapshots keep).
    pub fn whole(&self) -> Episode {
        let mut episode = self.episode.clone();
        episode.observations = self.obs.first_rows(self.profile.steps, self.obs_len);
        episode
    }
}

/// Rejections that depend on the table's state (the call then changes nothing).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TableError {
    #[error(
        "pinned demos need {needed} rows but the demos table holds {capacity} and already pins {pinned}"
    )]
    PinnedOverCapacity {
        needed: usize,
        pinned: usize,
        capacity: usize,
    },
    #[error("the demos table is empty")]
    Empty,
}

/// What an insertion did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InsertOutcome {
    pub episodes: u64,
    pub rows: u64,
    /// Episodes evicted (new ones that did not make the cut included).
    pub evicted: u64,
    pub replicas: u64,
    pub rescored: u64,
}

/// The paper's buffer table for the demos table.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DemoStats {
    pub episodes: u64,
    pub rows: u64,
    pub levels: u64,
    pub mean_return: f64,
    pub mean_length: f64,
    pub distinct_observations: u64,
    /// Observation bytes held in memory as received, and LZ4-compressed.
    pub obs_bytes_raw: u64,
    pub obs_bytes_lz4: u64,
}

#[derive(Debug)]
pub struct DemoTable {
    config: DemosConfig,
    counts: VisitCounts,
    episodes: BTreeMap<u64, StoredEpisode>,
    /// Evictable (unpinned) episodes, lowest first.
    rank: BTreeSet<RankKey>,
    /// Observation id -> ids of stored episodes that contain it (each once).
    by_obs: Vec<Vec<u64>>,
    /// One-per-level mode: the unpinned episode held for each (env id, level seed).
    level_best: HashMap<(String, u64), u64>,
    rows: usize,
    pinned_rows: usize,
    /// Observation bytes held uncompressed / compressed ([`HeldObs::held_bytes`]).
    obs_bytes_raw: usize,
    obs_bytes_lz4: usize,
    next_id: u64,
    /// Batches applied so far (seeds each batch's replication draws).
    batches: u64,
    /// Cumulative row ends per episode in id order, rebuilt lazily for sampling.
    sampler: Option<Vec<(usize, u64)>>,
}

impl DemoTable {
    pub fn new(config: DemosConfig) -> Self {
        Self {
            config,
            counts: VisitCounts::default(),
            episodes: BTreeMap::new(),
            rank: BTreeSet::new(),
            by_obs: Vec::new(),
            level_best: HashMap::new(),
            rows: 0,
            pinned_rows: 0,
            obs_bytes_raw: 0,
            obs_bytes_lz4: 0,
            next_id: 0,
            batches: 0,
            sampler: None,
        }
    }

    pub fn config(&self) -> &DemosConfig {
        &self.config
    }

    fn weights(&self) -> Weights {
        Weights {
            w0: self.config.w0,
            w1: self.config.w1,
            w2: self.config.w2,
        }
    }

    /// Whether the visit counts are kept: only S_local and S_global read them, so with
    /// `w1 = w2 = 0` (Buffer_1ep, Procgen's RAPID weights) no observation is interned. On
    /// Procgen every frame is a new observation (12 KiB each), so counting them would hold
    /// every frame ever seen.
    fn counts_observations(&self) -> bool {
        self.config.w1 != 0.0 || self.config.w2 != 0.0
    }

    /// The observation profile of an episode's rows (interned when counts are kept).
    fn profile_of(&mut self, observations: &[u8], steps: usize) -> ObsProfile {
        if !self.counts_observations() {
            return ObsProfile::uncounted(steps);
        }
        let obs_len = observations.len() / steps;
        let ids: Vec<ObsId> = observations
            .chunks_exact(obs_len)
            .map(|obs| self.counts.intern(obs))
            .collect();
        ObsProfile::new(&ids)
    }

    fn pins(&self, origin: Origin) -> bool {
        origin == Origin::Offline && self.config.offline == OfflinePolicy::Pinned
    }

    /// Rejections that depend on the table (episodes are assumed validated).
    pub fn check(&self, episodes: &[Episode], origin: Origin) -> Result<(), TableError> {
        if self.pins(origin) && self.config.rank != Rank::OnePerLevel {
            let needed: usize = episodes.iter().map(|e| e.actions.len()).sum();
            if self.pinned_rows + needed > self.config.capacity {
                return Err(TableError::PinnedOverCapacity {
                    needed,
                    pinned: self.pinned_rows,
                    capacity: self.config.capacity,
                });
            }
        }
        Ok(())
    }

    /// Inserts validated episodes (each at least one step) that passed [`Self::check`].
    pub fn insert(&mut self, episodes: Vec<Episode>, origin: Origin) -> InsertOutcome {
        let pinned = self.pins(origin);
        self.batches += 1;
        let mut outcome = InsertOutcome::default();
        let mut touched: Vec<ObsId> = Vec::new();
        let mut new_ids = Vec::with_capacity(episodes.len());
        for episode in episodes {
            let steps = episode.actions.len();
            let profile = self.profile_of(&episode.observations, steps);
            // Counts first: every finished episode counts +1 per step (repeats included)
            // before any score is computed, as the paper's counter does.
            for &(id, times) in &profile.distinct {
                self.counts.add(id, u64::from(times));
                touched.push(id);
            }
            outcome.episodes += 1;
            outcome.rows += steps as u64;
            new_ids.push(self.store(episode, profile, pinned, false));
        }
        outcome.rescored = self.rescore_touched(touched);
        if !self.counts_observations() {
            // No observation was counted, so none was touched: score the new ones here.
            for &id in &new_ids {
                self.rescore(id);
            }
            outcome.rescored += new_ids.len() as u64;
        }
        outcome.evicted += match self.config.rank {
            Rank::Rapid | Rank::Fifo => self.evict_to_capacity(),
            Rank::OnePerLevel => self.keep_best_per_level(&new_ids),
        };
        if origin == Origin::Offline
            && self.config.fill == Fill::Replicate
            && self.config.rank != Rank::OnePerLevel
        {
            outcome.replicas = self.replicate(&new_ids);
        }
        outcome
    }

    /// Adds an episode (score not yet computed) and indexes its observations. They are
    /// held as received while the table's uncompressed observations stay within
    /// `demos.obs_memory_budget_mb`, and compressed beyond it.
    fn store(
        &mut self,
        mut episode: Episode,
        profile: ObsProfile,
        pinned: bool,
        replica: bool,
    ) -> u64 {
        let observations = std::mem::take(&mut episode.observations);
        let obs_len = observations.len() / profile.steps;
        let budget = self.config.obs_memory_budget_mb.saturating_mul(1 << 20);
        let obs = if (self.obs_bytes_raw + observations.len()) as u64 > budget {
            HeldObs::compress(&observations, obs_len)
        } else {
            HeldObs::Raw(observations)
        };
        self.store_held(episode, obs, obs_len, profile, pinned, replica)
    }

    /// [`Self::store`] of an episode whose observations are already held.
    fn store_held(
        &mut self,
        episode: Episode,
        obs: HeldObs,
        obs_len: usize,
        profile: ObsProfile,
        pinned: bool,
        replica: bool,
    ) -> u64 {
        *self.obs_bytes_mut(&obs) += obs.held_bytes();
        let id = self.next_id;
        self.next_id += 1;
        for &(obs, _) in &profile.distinct {
            let obs = obs as usize;
            if self.by_obs.len() <= obs {
                self.by_obs.resize_with(obs + 1, Vec::new);
            }
            self.by_obs[obs].push(id);
        }
        let steps = profile.steps;
        let ext = score::extrinsic(&episode.rewards);
        let local = score::local(&profile);
        self.rows += steps;
        if pinned {
            self.pinned_rows += steps;
        }
        self.episodes.insert(
            id,
            StoredEpisode {
                episode,
                obs,
                obs_len,
                profile,
                ext,
                local,
                global: f64::NAN,
                score: f64::NAN,
                pinned,
                kept_rows: steps,
                replica,
            },
        );
        self.sampler = None;
        id
    }

    fn obs_bytes_mut(&mut self, obs: &HeldObs) -> &mut usize {
        if obs.is_compressed() {
            &mut self.obs_bytes_lz4
        } else {
            &mut self.obs_bytes_raw
        }
    }

    fn key(&self, id: u64, stored: &StoredEpisode) -> RankKey {
        let score = match (self.config.rank, self.config.tie_break) {
            (Rank::Fifo, _) => 0.0,
            // `S - 1e-10 * longevity`, where longevity = insertions since the episode entered
            // = (insertions now) - id: the first term is the same for every stored episode,
            // so `S + 1e-10 * id` orders them the same way and never needs updating.
            (Rank::Rapid, TieBreak::Longevity) => stored.score + LONGEVITY_WEIGHT * id as f64,
            (Rank::Rapid, TieBreak::Newer) | (Rank::OnePerLevel, _) => stored.score,
        };
        RankKey {
            score: TotalF64(score),
            id,
        }
    }

    /// Recomputes every stored episode holding one of `touched`; returns how many.
    fn rescore_touched(&mut self, touched: Vec<ObsId>) -> u64 {
        let affected: BTreeSet<u64> = touched
            .into_iter()
            .flat_map(|obs| self.by_obs[obs as usize].iter().copied())
            .collect();
        for &id in &affected {
            self.rescore(id);
        }
        affected.len() as u64
    }

    fn rescore(&mut self, id: u64) {
        let weights = self.weights();
        let stored = &self.episodes[&id];
        let old_key = self.key(id, stored);
        let global = score::global(&stored.profile, &self.counts);
        let total = score::total(weights, stored.ext, stored.local, global);
        let pinned = stored.pinned;
        let stored = self
            .episodes
            .get_mut(&id)
            .expect("rescored episode is stored");
        stored.global = global;
        stored.score = total;
        if !pinned {
            self.rank.remove(&old_key);
            let key = self.key(id, &self.episodes[&id]);
            self.rank.insert(key);
        }
    }

    fn remove(&mut self, id: u64) -> StoredEpisode {
        let stored = self
            .episodes
            .remove(&id)
            .expect("removed episode is stored");
        self.rank.remove(&self.key(id, &stored));
        for &(obs, _) in &stored.profile.distinct {
            let holders = &mut self.by_obs[obs as usize];
            if let Some(at) = holders.iter().position(|&h| h == id) {
                holders.swap_remove(at);
            }
        }
        self.rows -= stored.kept_rows;
        if stored.pinned {
            self.pinned_rows -= stored.kept_rows;
        }
        *self.obs_bytes_mut(&stored.obs) -= stored.obs.held_bytes();
        let level = (stored.episode.env_id.clone(), stored.episode.level_seed);
        if self.level_best.get(&level) == Some(&id) {
            self.level_best.remove(&level);
        }
        self.sampler = None;
        stored
    }

    /// Rapid and FIFO: drop the lowest-ranked episodes until the rows fit (whole episodes,
    /// or, with `row_truncation`, the last one cut down to the rows that still fit).
    fn evict_to_capacity(&mut self) -> u64 {
        let mut evicted = 0;
        while self.rows > self.config.capacity {
            let Some(&lowest) = self.rank.first() else {
                break;
            };
            let excess = self.rows - self.config.capacity;
            let stored = self.episodes.get_mut(&lowest.id).expect("ranked is stored");
            if self.config.row_truncation && stored.kept_rows > excess {
                stored.kept_rows -= excess;
                self.rows -= excess;
                self.sampler = None;
                break;
            }
            self.remove(lowest.id);
            evicted += 1;
        }
        evicted
    }

    /// One-per-level: each new unpinned episode competes with its level's holder; the
    /// higher return wins, then the fewer steps; on a full tie the holder stays.
    fn keep_best_per_level(&mut self, new_ids: &[u64]) -> u64 {
        let mut evicted = 0;
        for &id in new_ids {
            let stored = &self.episodes[&id];
            if stored.pinned {
                continue;
            }
            let level = (stored.episode.env_id.clone(), stored.episode.level_seed);
            let Some(&holder) = self.level_best.get(&level) else {
                self.level_best.insert(level, id);
                continue;
            };
            let held = &self.episodes[&holder];
            let better = stored.ext > held.ext
                || (stored.ext == held.ext && stored.profile.steps < held.profile.steps);
            if better {
                self.remove(holder);
                self.level_best.insert(level, id);
            } else {
                self.remove(id);
            }
            evicted += 1;
        }
        evicted
    }

    /// "Filled to max capacity": whole copies of the batch's surviving episodes, drawn
    /// uniformly (seeded by the table seed and the batch number), while one still fits.
    fn replicate(&mut self, new_ids: &[u64]) -> u64 {
        let originals: Vec<u64> = new_ids
            .iter()
            .copied()
            .filter(|id| self.episodes.contains_key(id))
            .collect();
        let mut rng = Pcg64::seed_from_u64(
            self.config.seed ^ self.batches.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let mut made = 0;
        loop {
            let room = self.config.capacity.saturating_sub(self.rows);
            let fitting: Vec<u64> = originals
                .iter()
                .copied()
                .filter(|id| self.episodes[id].kept_rows <= room)
                .collect();
            if fitting.is_empty() {
                return made;
            }
            let source = &self.episodes[&fitting[rng.random_range(0..fitting.len())]];
            let (episode, obs, obs_len, profile, pinned) = (
                source.episode.clone(),
                source.obs.clone(),
                source.obs_len,
                source.profile.clone(),
                source.pinned,
            );
            let id = self.store_held(episode, obs, obs_len, profile, pinned, true);
            self.rescore(id);
            made += 1;
        }
    }
}
