//! Which level each episode runs on: uniform with replacement over a seed range, as in the
//! paper (training levels, and a disjoint range of test levels), from a seeded generator.

use rand::Rng;
use rand_pcg::Pcg64;

use crate::EnvError;

/// Level seeds `start .. start + count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeedRange {
    pub start: u64,
    pub count: u64,
}

impl SeedRange {
    pub fn new(start: u64, count: u64) -> Result<Self, EnvError> {
        if count == 0 || start.checked_add(count).is_none() {
            return Err(EnvError::InvalidOption {
                name: "levels".into(),
                reason: format!("seed range {start}+{count} must be non-empty and fit in u64"),
            });
        }
        Ok(Self { start, count })
    }

    pub fn end(&self) -> u64 {
        self.start + self.count
    }

    pub fn contains(&self, seed: u64) -> bool {
        (self.start..self.end()).contains(&seed)
    }

    pub fn overlaps(&self, other: &SeedRange) -> bool {
        self.start < other.end() && other.start < self.end()
    }
}

/// Draws level seeds for one env slot. Each slot has its own stream (derived from the
/// sampler seed and the slot index), so results do not depend on how slots are split
/// across threads.
#[derive(Debug, Clone)]
pub struct LevelSampler {
    range: SeedRange,
    rng: Pcg64,
}

impl LevelSampler {
    pub fn new(range: SeedRange, sampler_seed: u64, slot: usize) -> Self {
        // PCG streams: one per slot, same state seed.
        let rng = Pcg64::new(
            u128::from(sampler_seed) | (0xcafe_f00d_u128 << 64),
            slot as u128,
        );
        Self { range, rng }
    }

    /// Training and test samplers over ranges that must not share a level.
    pub fn check_disjoint(train: SeedRange, test: SeedRange) -> Result<(), EnvError> {
        if train.overlaps(&test) {
            return Err(EnvError::InvalidOption {
                name: "test levels".into(),
                reason: format!(
                    "test seeds {}..{} overlap training seeds {}..{}",
                    test.start,
                    test.end(),
                    train.start,
                    train.end()
                ),
            });
        }
        Ok(())
    }

    pub fn range(&self) -> SeedRange {
        self.range
    }

    /// The generator as it stands (the next draws follow from it).
    pub fn generator(&self) -> &Pcg64 {
        &self.rng
    }

    /// Continues from `rng`, a [`Self::generator`] of this sampler's stream.
    pub fn set_generator(&mut self, rng: Pcg64) {
        self.rng = rng;
    }

    /// The next episode's level.
    pub fn sample(&mut self) -> u64 {
        self.range.start + self.rng.random_range(0..self.range.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_stay_in_range_repeat_per_seed_and_differ_per_slot() {
        let range = SeedRange::new(100, 10).unwrap();
        let draw = |slot| {
            let mut sampler = LevelSampler::new(range, 7, slot);
            (0..200).map(|_| sampler.sample()).collect::<Vec<_>>()
        };
        let first = draw(0);
        assert!(first.iter().all(|&s| range.contains(s)));
        assert_eq!(first, draw(0));
        assert_ne!(first, draw(1));
        // With replacement: 200 draws over 10 levels must repeat and cover them all.
        let mut distinct = first.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), 10);
    }

    #[test]
    fn overlapping_or_empty_ranges_are_rejected() {
        let train = SeedRange::new(0, 10_000).unwrap();
        assert!(LevelSampler::check_disjoint(train, SeedRange::new(10_000, 100).unwrap()).is_ok());
        assert!(LevelSampler::check_disjoint(train, SeedRange::new(9_999, 100).unwrap()).is_err());
        assert!(SeedRange::new(5, 0).is_err());
        assert!(SeedRange::new(u64::MAX, 2).is_err());
    }
}
