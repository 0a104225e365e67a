//! An evaluation's numbers from its episodes: mean and spread of return, success rate,
//! mean length, and the same by level.

use std::collections::BTreeMap;

use headstart_actor::{EpisodeResult, Evaluation};

/// An evaluation's numbers: the summary, the spread of returns and per-level results.
pub(super) struct Report {
    pub(super) summary: Evaluation,
    pub(super) std_return: f64,
    /// (level, episodes, mean return, success rate), by level.
    pub(super) per_level: Vec<(u64, usize, f64, f64)>,
}

impl Report {
    pub(super) fn of(policy_version: u64, episodes: &[EpisodeResult]) -> Self {
        let summary = Evaluation::of(policy_version, episodes);
        let mean = summary.mean_return;
        let variance = episodes
            .iter()
            .map(|e| (e.episode_return - mean).powi(2))
            .sum::<f64>()
            / episodes.len() as f64;
        let mut by_level: BTreeMap<u64, (usize, f64, usize)> = BTreeMap::new();
        for e in episodes {
            let entry = by_level.entry(e.level).or_default();
            entry.0 += 1;
            entry.1 += e.episode_return;
            entry.2 += usize::from(e.success);
        }
        let per_level = by_level
            .into_iter()
            .map(|(level, (n, total, wins))| (level, n, total / n as f64, wins as f64 / n as f64))
            .collect();
        Self {
            summary,
            std_return: variance.sqrt(),
            per_level,
        }
    }
}
