//! The ordered index of evictable episodes: lowest key first, evicted first.

use std::cmp::Ordering;

/// An f64 with a total order (`f64::total_cmp`); scores are finite because rewards are
/// validated finite, so this is the usual numeric order.
#[derive(Debug, Clone, Copy)]
pub struct TotalF64(pub f64);

impl PartialEq for TotalF64 {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for TotalF64 {}

impl PartialOrd for TotalF64 {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for TotalF64 {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// Rank of one episode: by score, then by insertion id. The smallest key goes first, so
/// among equal scores the *older* episode is evicted and the newer one wins. This is the
/// exact form of the paper's `- 1e-10 * longevity` tie-break (docs/METHOD.md 1.1), without
/// letting the tie-break move scores that differ by less than 1e-10 * age.
/// FIFO mode uses a constant score, so the key is the insertion order alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct RankKey {
    pub score: TotalF64,
    pub id: u64,
}
