//! The paper's buffer table (Tables `tab:buffer_metada*`): number of levels, trajectories
//! per level, mean (s,a) pairs per trajectory and mean return, plus success rate and an
//! episode-length histogram. Computed from the small columns only (no observations).

use std::collections::BTreeSet;

use serde::Serialize;

/// One bar of the length histogram: episodes with `min_length <= length <= max_length`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct LengthBin {
    pub min_length: u32,
    pub max_length: u32,
    pub episodes: u64,
}

/// Summary of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetStats {
    pub episodes: u64,
    pub steps: u64,
    /// Distinct level seeds.
    pub levels: u64,
    pub trajectories_per_level: f64,
    /// Mean (s,a) pairs per trajectory.
    pub mean_length: f64,
    pub mean_return: f64,
    /// Fraction of episodes with a positive return (MiniGrid pays reward only on success).
    pub success_rate: f64,
    pub min_length: u32,
    pub max_length: u32,
    pub length_histogram: Vec<LengthBin>,
}

/// Number of bars in the histogram (fewer when the lengths span fewer values).
pub const HISTOGRAM_BINS: u32 = 10;

/// Computes the table from per-episode lengths, level seeds and returns.
/// An empty dataset gives zeros and an empty histogram.
pub fn compute_stats(
    episode_lengths: &[u32],
    level_seeds: &[u64],
    returns: &[f32],
) -> DatasetStats {
    let episodes = episode_lengths.len() as u64;
    let steps: u64 = episode_lengths.iter().map(|&l| u64::from(l)).sum();
    let levels = level_seeds.iter().collect::<BTreeSet<_>>().len() as u64;
    let ratio = |num: f64, den: u64| if den == 0 { 0.0 } else { num / den as f64 };
    let return_sum: f64 = returns.iter().map(|&r| f64::from(r)).sum();
    let successes = returns.iter().filter(|&&r| r > 0.0).count() as f64;
    let min_length = episode_lengths.iter().copied().min().unwrap_or(0);
    let max_length = episode_lengths.iter().copied().max().unwrap_or(0);
    DatasetStats {
        episodes,
        steps,
        levels,
        trajectories_per_level: ratio(episodes as f64, levels),
        mean_length: ratio(steps as f64, episodes),
        mean_return: ratio(return_sum, episodes),
        success_rate: ratio(successes, episodes),
        min_length,
        max_length,
        length_histogram: length_histogram(episode_lengths, min_length, max_length),
    }
}

/// Equal-width bins from the shortest to the longest episode, width
/// ceil((max - min + 1) / HISTOGRAM_BINS).
fn length_histogram(lengths: &[u32], min_length: u32, max_length: u32) -> Vec<LengthBin> {
    if lengths.is_empty() {
        return Vec::new();
    }
    let span = max_length - min_length + 1;
    let width = span.div_ceil(HISTOGRAM_BINS);
    let bins = span.div_ceil(width);
    let mut histogram: Vec<LengthBin> = (0..bins)
        .map(|bin| LengthBin {
            min_length: min_length + bin * width,
            max_length: (min_length + (bin + 1) * width - 1).min(max_length),
            episodes: 0,
        })
        .collect();
    for &length in lengths {
        histogram[((length - min_length) / width) as usize].episodes += 1;
    }
    histogram
}
