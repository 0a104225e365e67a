//! Global visit counts N(obs), keyed by the exact observation bytes (docs/METHOD.md 1.1:
//! the paper keys a dict by the flattened observation tuple, never resets it, and adds +1
//! per step of every finished episode, repeats included).
//!
//! Observations are interned to dense ids so episodes can hold `u32`s instead of copies.

use std::collections::HashMap;

/// Dense id of a distinct observation.
pub type ObsId = u32;

#[derive(Debug, Default, Clone)]
pub struct VisitCounts {
    ids: HashMap<Box<[u8]>, ObsId>,
    /// Key bytes by id (for snapshots), in id order.
    keys: Vec<Box<[u8]>>,
    counts: Vec<u64>,
}

impl VisitCounts {
    /// The id of `obs`, creating it with count 0 when new.
    pub fn intern(&mut self, obs: &[u8]) -> ObsId {
        if let Some(&id) = self.ids.get(obs) {
            return id;
        }
        let id = ObsId::try_from(self.keys.len()).expect("fewer than 2^32 distinct observations");
        let key: Box<[u8]> = obs.into();
        self.ids.insert(key.clone(), id);
        self.keys.push(key);
        self.counts.push(0);
        id
    }

    /// Adds `by` visits to `id`.
    /// Saturates: a count restored from a damaged snapshot can be anything.
    pub fn add(&mut self, id: ObsId, by: u64) {
        let count = &mut self.counts[id as usize];
        *count = count.saturating_add(by);
    }

    pub fn count(&self, id: ObsId) -> u64 {
        self.counts[id as usize]
    }

    /// Count of an observation given by its bytes (0 when never seen).
    pub fn count_of(&self, obs: &[u8]) -> u64 {
        self.ids.get(obs).map_or(0, |&id| self.count(id))
    }

    /// Distinct observations seen.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// (bytes, count) in id order: restoring them in this order gives the same ids.
    pub fn entries(&self) -> impl Iterator<Item = (&[u8], u64)> {
        self.keys
            .iter()
            .zip(&self.counts)
            .map(|(key, &count)| (&key[..], count))
    }
}
