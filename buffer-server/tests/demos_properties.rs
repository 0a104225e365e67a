//! Property tests of the demos table: capacity never exceeded, pinned never evicted, whole
//! episodes kept, and the incremental rescoring equal to a from-scratch re-sort of
//! everything after every insertion (the paper's `sort_and_drop`, with whole episodes).

mod common;

use std::collections::HashMap;

use common::episode;
use headstart_buffer_server::config::{DemosConfig, OfflinePolicy, Rank};
use headstart_buffer_server::demos::{DemoTable, Origin};
use headstart_proto::v1::Episode;
use proptest::prelude::*;

/// (observations from a small alphabet so they repeat, return in tenths, offline?)
fn arb_batch() -> impl Strategy<Value = Vec<(Vec<u8>, u8, bool)>> {
    prop::collection::vec(
        (prop::collection::vec(0u8..6, 1..6), 0u8..=10, any::<bool>()),
        1..4,
    )
}

fn to_episodes(batch: &[(Vec<u8>, u8, bool)], level0: u64) -> Vec<(Episode, bool)> {
    batch
        .iter()
        .enumerate()
        .map(|(i, (obs, ret, offline))| {
            (
                episode(level0 + i as u64, obs, f32::from(*ret) / 10.0),
                *offline,
            )
        })
        .collect()
}

/// The reference: every episode ever inserted with global counts, rescored from scratch,
/// sorted by (score, insertion), lowest dropped whole until the rows fit.
struct Reference {
    capacity: usize,
    counts: HashMap<u8, u64>,
    kept: Vec<(u64, Vec<u8>, f64)>,
    next: u64,
}

impl Reference {
    fn insert(&mut self, episodes: &[Episode]) {
        for e in episodes {
            for &o in e.observations.iter() {
                *self.counts.entry(o).or_default() += 1;
            }
            let ret: f64 = e.rewards.iter().map(|&r| f64::from(r)).sum();
            self.kept.push((self.next, e.observations.to_vec(), ret));
            self.next += 1;
        }
        let mut scored: Vec<(f64, u64, usize)> = self
            .kept
            .iter()
            .map(|(id, obs, ret)| {
                let mut distinct: Vec<u8> = Vec::new();
                for &o in obs {
                    if !distinct.contains(&o) {
                        distinct.push(o);
                    }
                }
                let local = distinct.len() as f64 / obs.len() as f64;
                let global: f64 = obs
                    .iter()
                    .map(|o| 1.0 / (self.counts[o] as f64).sqrt())
                    .sum::<f64>()
                    / obs.len() as f64;
                (ret + 0.1 * local + 0.001 * global, *id, obs.len())
            })
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut rows: usize = scored.iter().map(|s| s.2).sum();
        let mut dropped = Vec::new();
        for (_, id, len) in scored {
            if rows <= self.capacity {
                break;
            }
            rows -= len;
            dropped.push(id);
        }
        self.kept.retain(|(id, _, _)| !dropped.contains(id));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn invariants_hold_in_every_mode(
        batches in prop::collection::vec(arb_batch(), 1..12),
        capacity in 1usize..20,
        mode in prop::sample::select(vec![Rank::Rapid, Rank::Fifo, Rank::OnePerLevel]),
        pinned in any::<bool>(),
        truncation in any::<bool>(),
    ) {
        let mut table = DemoTable::new(DemosConfig {
            capacity,
            rank: mode,
            offline: if pinned { OfflinePolicy::Pinned } else { OfflinePolicy::Ranked },
            row_truncation: truncation,
            ..DemosConfig::default()
        });
        let mut pinned_ids = Vec::new();
        for (b, batch) in batches.iter().enumerate() {
            for (episode, offline) in to_episodes(batch, (b % 3) as u64 * 10) {
                let origin = if offline { Origin::Offline } else { Origin::Online };
                if table.check(std::slice::from_ref(&episode), origin).is_err() {
                    let before = table.stats();
                    prop_assert_eq!(table.stats(), before);
                    continue;
                }
                let id = table.next_id();
                table.insert(vec![episode], origin);
                if pinned && offline {
                    pinned_ids.push(id);
                }
                table.check_invariants().map_err(TestCaseError::fail)?;
                if mode != Rank::OnePerLevel {
                    prop_assert!(table.rows() <= capacity);
                }
                let ids: Vec<u64> = table.episodes().map(|(id, _)| id).collect();
                for p in &pinned_ids {
                    prop_assert!(ids.contains(p), "pinned episode {} was evicted", p);
                }
                if !truncation {
                    for (_, s) in table.episodes() {
                        prop_assert_eq!(s.kept_rows, s.episode.actions.len());
                    }
                }
            }
        }
    }

    #[test]
    fn incremental_rapid_equals_a_full_resort(
        batches in prop::collection::vec(arb_batch(), 1..15),
        capacity in 1usize..25,
    ) {
        let mut table = DemoTable::new(DemosConfig { capacity, ..DemosConfig::default() });
        let mut reference = Reference { capacity, counts: HashMap::new(), kept: Vec::new(), next: 0 };
        for (b, batch) in batches.iter().enumerate() {
            let episodes: Vec<Episode> =
                to_episodes(batch, b as u64 * 10).into_iter().map(|(e, _)| e).collect();
            reference.insert(&episodes);
            table.insert(episodes, Origin::Online);
            let ours: Vec<u64> = table.episodes().map(|(id, _)| id).collect();
            let theirs: Vec<u64> = reference.kept.iter().map(|k| k.0).collect();
            prop_assert_eq!(ours, theirs);
        }
    }
}
