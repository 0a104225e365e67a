//! The demos table against hand-computed small cases: the RAPID score terms, when counts
//! move, and every ranking / population mode.

mod common;

use common::episode;
use headstart_buffer_server::config::{DemosConfig, Fill, OfflinePolicy, Rank, TieBreak};
use headstart_buffer_server::demos::{DemoTable, Origin, TableError};

fn table(capacity: usize, rank: Rank) -> DemoTable {
    DemoTable::new(DemosConfig {
        capacity,
        rank,
        ..DemosConfig::default()
    })
}

/// (level, kept rows) of every stored episode, by insertion.
fn held(table: &DemoTable) -> Vec<(u64, usize)> {
    table
        .episodes()
        .map(|(_, s)| (s.episode.level_seed, s.kept_rows))
        .collect()
}

fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-12, "{a} != {b}");
}

#[test]
fn rapid_score_terms_match_the_hand_computation() {
    let mut t = table(100, Rank::Rapid);
    // A: obs 1,2,1, return 0.5. After counting A: N(1)=2, N(2)=1.
    t.insert(vec![episode(0, &[1, 2, 1], 0.5)], Origin::Online);
    let (_, a) = t.episodes().next().unwrap();
    close(a.ext, 0.5);
    close(a.local, 2.0 / 3.0);
    let global_a = (1.0 / 2f64.sqrt() + 1.0 + 1.0 / 2f64.sqrt()) / 3.0;
    close(a.global, global_a);
    close(a.score, 0.5 + 0.1 * (2.0 / 3.0) + 0.001 * global_a);

    // B: obs 2,3, return 1. Counts become N(1)=2, N(2)=2, N(3)=1 *before* B is scored,
    // and A (which holds obs 2) is rescored with them.
    let outcome = t.insert(vec![episode(1, &[2, 3], 1.0)], Origin::Online);
    assert_eq!(outcome.rescored, 2);
    let stored: Vec<_> = t.episodes().map(|(_, s)| s.clone()).collect();
    close(stored[0].global, 1.0 / 2f64.sqrt());
    close(stored[1].global, (1.0 / 2f64.sqrt() + 1.0) / 2.0);
    close(stored[1].local, 1.0);
    close(
        stored[1].score,
        1.0 + 0.1 + 0.001 * (1.0 / 2f64.sqrt() + 1.0) / 2.0,
    );
    assert_eq!(t.counts().count_of(&[1]), 2);
    assert_eq!(t.counts().count_of(&[2]), 2);
    assert_eq!(t.counts().count_of(&[3]), 1);
    t.check_invariants().unwrap();
}

#[test]
fn counts_cover_episodes_that_are_not_kept() {
    let mut t = table(2, Rank::Rapid);
    t.insert(vec![episode(0, &[9, 9], 1.0)], Origin::Online);
    // Longer than the capacity: counted, then evicted at once.
    let outcome = t.insert(vec![episode(1, &[9, 9, 9], 1.0)], Origin::Online);
    assert_eq!(outcome.evicted, 1);
    assert_eq!(held(&t), [(0, 2)]);
    assert_eq!(t.counts().count_of(&[9]), 5);
    // The kept episode's S_global uses N(9) = 5.
    let (_, kept) = t.episodes().next().unwrap();
    close(kept.global, 1.0 / 5f64.sqrt());
    t.check_invariants().unwrap();
}

#[test]
fn rapid_keeps_the_best_whole_episodes() {
    let mut t = table(4, Rank::Rapid);
    t.insert(vec![episode(0, &[1, 2, 1], 0.5)], Origin::Online);
    t.insert(vec![episode(1, &[2, 3], 1.0)], Origin::Online);
    // 5 rows > 4: the lower-scoring A goes whole.
    assert_eq!(held(&t), [(1, 2)]);
    assert_eq!(t.rows(), 2);
    t.check_invariants().unwrap();
}

#[test]
fn row_truncation_keeps_a_partial_episode_like_the_paper() {
    let mut t = DemoTable::new(DemosConfig {
        capacity: 4,
        row_truncation: true,
        ..DemosConfig::default()
    });
    t.insert(vec![episode(0, &[1, 2, 1], 0.5)], Origin::Online);
    t.insert(vec![episode(1, &[2, 3], 1.0)], Origin::Online);
    assert_eq!(held(&t), [(0, 2), (1, 2)]);
    assert_eq!(t.rows(), 4);
    let (_, cut) = t.episodes().next().unwrap();
    let exported = DemoTable::export(cut);
    assert_eq!(&exported.observations[..], &[1, 2]);
    assert_eq!(exported.rewards.len(), 2);
    t.check_invariants().unwrap();
}

#[test]
fn among_equal_scores_the_newer_episode_wins() {
    let mut t = DemoTable::new(DemosConfig {
        capacity: 2,
        w1: 0.0,
        w2: 0.0,
        ..DemosConfig::default()
    });
    t.insert(vec![episode(0, &[1, 2], 1.0)], Origin::Online);
    t.insert(vec![episode(1, &[3, 4], 1.0)], Origin::Online);
    assert_eq!(held(&t), [(1, 2)]);
    // A lower score never displaces a higher one, however new.
    t.insert(vec![episode(2, &[5, 6], 0.5)], Origin::Online);
    assert_eq!(held(&t), [(1, 2)]);
}

#[test]
fn fifo_keeps_the_newest_regardless_of_score() {
    let mut t = table(4, Rank::Fifo);
    t.insert(vec![episode(0, &[1, 2], 1.0)], Origin::Online);
    t.insert(vec![episode(1, &[3, 4], 0.0)], Origin::Online);
    t.insert(vec![episode(2, &[5, 6], 0.0)], Origin::Online);
    assert_eq!(held(&t), [(1, 2), (2, 2)]);
    t.check_invariants().unwrap();
}

#[test]
fn one_per_level_keeps_best_return_then_fewest_steps_and_no_cap() {
    let mut t = table(1, Rank::OnePerLevel);
    t.insert(vec![episode(5, &[1, 2, 3], 0.5)], Origin::Online);
    t.insert(vec![episode(5, &[1, 2, 3, 4, 5], 0.8)], Origin::Online); // higher return wins
    assert_eq!(held(&t), [(5, 5)]);
    t.insert(vec![episode(5, &[1, 2, 3, 4], 0.8)], Origin::Online); // same return, shorter
    assert_eq!(held(&t), [(5, 4)]);
    t.insert(vec![episode(5, &[7, 7, 7, 7], 0.8)], Origin::Online); // full tie: holder stays
    let (_, holder) = t.episodes().next().unwrap();
    assert_eq!(&DemoTable::export(holder).observations[..], &[1, 2, 3, 4]);
    t.insert(vec![episode(5, &[1], 0.1)], Origin::Online); // lower return loses
    // Level 6 never succeeds: the shortest failed episode is kept (the paper's max_score=0).
    t.insert(
        vec![episode(6, &[1, 2], 0.0), episode(6, &[3], 0.0)],
        Origin::Online,
    );
    assert_eq!(held(&t), [(5, 4), (6, 1)]);
    // The row capacity (1) does not apply, as in the paper's store_one_episode.
    assert_eq!(t.rows(), 5);
    t.check_invariants().unwrap();
    assert_eq!(t.stats().levels, 2);
}

#[test]
fn pinned_demos_are_never_evicted_and_cannot_overfill() {
    let mut t = DemoTable::new(DemosConfig {
        capacity: 4,
        offline: OfflinePolicy::Pinned,
        ..DemosConfig::default()
    });
    t.insert(vec![episode(0, &[1, 2], 0.0)], Origin::Offline);
    t.insert(vec![episode(1, &[3, 4], 1.0)], Origin::Online);
    t.insert(vec![episode(2, &[5, 6], 1.0)], Origin::Online);
    // The pinned, lowest-scoring demo stays; the older of the equal online ones goes.
    assert_eq!(held(&t), [(0, 2), (2, 2)]);
    let too_many = vec![episode(3, &[1, 2, 3], 0.0)];
    assert_eq!(
        t.check(&too_many, Origin::Offline),
        Err(TableError::PinnedOverCapacity {
            needed: 3,
            pinned: 2,
            capacity: 4
        })
    );
    t.check_invariants().unwrap();
}

#[test]
fn ranked_demos_compete_with_online_episodes() {
    let mut t = table(2, Rank::Rapid);
    t.insert(vec![episode(0, &[1, 2], 0.5)], Origin::Offline);
    t.insert(vec![episode(1, &[3, 4], 0.9)], Origin::Online);
    assert_eq!(held(&t), [(1, 2)]);
}

#[test]
fn filled_to_capacity_replicates_whole_demos_until_none_fits() {
    let config = DemosConfig {
        capacity: 10,
        fill: Fill::Replicate,
        seed: 3,
        ..DemosConfig::default()
    };
    let mut t = DemoTable::new(config.clone());
    let outcome = t.insert(vec![episode(0, &[1, 2, 3], 1.0)], Origin::Offline);
    // 3 + 3 + 3 = 9 rows; a fourth copy would not fit.
    assert_eq!(outcome.replicas, 2);
    assert_eq!(t.rows(), 9);
    assert_eq!(t.episodes().filter(|(_, s)| s.replica).count(), 2);
    // Copies are not new visits.
    assert_eq!(t.counts().count_of(&[1]), 1);
    t.check_invariants().unwrap();

    let mut t = DemoTable::new(config);
    t.insert(
        vec![episode(0, &[1, 2, 3], 1.0), episode(1, &[4, 5], 1.0)],
        Origin::Offline,
    );
    assert!(t.rows() > 8 && t.rows() <= 10, "rows {}", t.rows());
    // Online episodes then only replace rows they outscore.
    t.insert(vec![episode(2, &[6, 7], 0.0)], Origin::Online);
    assert!(t.episodes().all(|(_, s)| s.episode.level_seed != 2));
    t.check_invariants().unwrap();
}

#[test]
fn almost_empty_leaves_room() {
    let mut t = table(10, Rank::Rapid);
    t.insert(vec![episode(0, &[1, 2, 3], 1.0)], Origin::Offline);
    assert_eq!(t.rows(), 3);
}

#[test]
fn sampling_is_seeded_and_uniform_over_rows() {
    let mut t = table(100, Rank::Rapid);
    // Rows: action 0 in a 1-step episode, actions 0,1,2 in a 3-step one (actions = t % 7).
    t.insert(
        vec![episode(0, &[10], 1.0), episode(1, &[20, 21, 22], 1.0)],
        Origin::Online,
    );
    let (obs_a, act_a) = t.sample(40_000, 7).unwrap();
    let (obs_b, act_b) = t.sample(40_000, 7).unwrap();
    assert_eq!((&obs_a, &act_a), (&obs_b, &act_b));
    assert_ne!(t.sample(64, 8).unwrap().0, t.sample(64, 9).unwrap().0);
    // Each of the 4 rows about 10,000 times (a deterministic draw; bounds are ~10 sigma).
    for obs in [10u8, 20, 21, 22] {
        let n = obs_a.iter().filter(|&&o| o == obs).count();
        assert!((9_000..11_000).contains(&n), "obs {obs} drawn {n} times");
    }
    // Observations and actions stay paired.
    for (o, a) in obs_a.iter().zip(&act_a) {
        let expected = match o {
            10 | 20 => 0,
            21 => 1,
            22 => 2,
            _ => panic!("unknown obs {o}"),
        };
        assert_eq!(*a, expected);
    }
    assert_eq!(table(5, Rank::Rapid).sample(1, 0), Err(TableError::Empty));
}

#[test]
fn restore_gives_back_the_same_table() {
    let mut t = table(6, Rank::Rapid);
    for level in 0..6u8 {
        t.insert(
            vec![episode(
                u64::from(level),
                &[level, level + 1, 1],
                f32::from(level) / 10.0,
            )],
            Origin::Online,
        );
    }
    let copy = DemoTable::restore(
        t.config().clone(),
        t.counts()
            .entries()
            .map(|(k, c)| (k.to_vec(), c))
            .collect::<Vec<_>>(),
        t.episodes()
            .map(|(id, s)| (id, s.whole(), s.pinned, s.replica, s.kept_rows))
            .collect::<Vec<_>>(),
        t.next_id(),
        t.batches(),
    );
    copy.check_invariants().unwrap();
    assert_eq!(copy.stats(), t.stats());
    let scores = |t: &DemoTable| {
        t.episodes()
            .map(|(id, s)| (id, s.score))
            .collect::<Vec<_>>()
    };
    assert_eq!(scores(&copy), scores(&t));
}

/// The paper's `S - 1e-10 * longevity` ranking against the exact one: an episode scored
/// 2^-24 below an older one, 1,001 insertions later, outranks it only under `longevity`.
#[test]
fn the_longevity_tie_break_lets_a_slightly_lower_newer_episode_win() {
    let run = |tie_break| {
        let mut t = DemoTable::new(DemosConfig {
            capacity: 1,
            w1: 0.0,
            w2: 0.0,
            tie_break,
            ..DemosConfig::default()
        });
        t.insert(vec![episode(0, &[1], 1.0)], Origin::Online);
        for filler in 0..1000 {
            t.insert(vec![episode(1, &[2], 0.0)], Origin::Online);
            assert_eq!(t.rows(), 1, "filler {filler}");
        }
        let slightly_lower = 1.0 - f32::EPSILON / 2.0;
        t.insert(vec![episode(2, &[3], slightly_lower)], Origin::Online);
        t.check_invariants().unwrap();
        held(&t)
    };
    assert_eq!(run(TieBreak::Newer), [(0, 1)]);
    assert_eq!(run(TieBreak::Longevity), [(2, 1)]);
}

/// Episodes of varied length and return on a few levels, some repeating observations.
fn varied_episodes() -> Vec<headstart_proto::v1::Episode> {
    (0..40u64)
        .map(|i| {
            let steps = 1 + (i * 7 % 11) as usize;
            let obs: Vec<u8> = (0..steps)
                .map(|t| ((i as usize * 3 + t) % 13) as u8)
                .collect();
            episode(i % 9, &obs, (i % 4) as f32 * 0.25)
        })
        .collect()
}

#[test]
fn observations_past_the_memory_budget_are_held_compressed_and_read_back_exactly() {
    let config = |budget_mb| DemosConfig {
        capacity: 60,
        row_truncation: true,
        obs_memory_budget_mb: budget_mb,
        ..DemosConfig::default()
    };
    let (mut raw, mut lz4) = (DemoTable::new(config(1024)), DemoTable::new(config(0)));
    let same_exports = |raw: &DemoTable, lz4: &DemoTable| {
        for ((_, a), (_, b)) in raw.episodes().zip(lz4.episodes()) {
            assert_eq!(DemoTable::export(a), DemoTable::export(b));
            assert_eq!(a.whole(), b.whole());
            assert_eq!(a.score, b.score);
        }
    };
    let mut cut_seen = false;
    for e in varied_episodes().into_iter().chain(varied_episodes()) {
        raw.insert(vec![e.clone()], Origin::Online);
        lz4.insert(vec![e], Origin::Online);
        same_exports(&raw, &lz4);
        cut_seen |= raw.episodes().any(|(_, s)| s.kept_rows < s.profile.steps);
    }
    assert!(
        cut_seen,
        "no episode was ever truncated: the test misses the cut export"
    );
    let (raw_stats, lz4_stats) = (raw.stats(), lz4.stats());
    assert!(
        raw_stats.obs_bytes_raw > 0 && raw_stats.obs_bytes_lz4 == 0,
        "{raw_stats:?}"
    );
    assert!(
        lz4_stats.obs_bytes_raw == 0 && lz4_stats.obs_bytes_lz4 > 0,
        "{lz4_stats:?}"
    );
    // Compression changes nothing a reader sees: rows held, samples, exports (truncated
    // episodes included, checked after every insertion), scores.
    assert_eq!(held(&raw), held(&lz4));
    for seed in 0..5 {
        assert_eq!(raw.sample(64, seed).unwrap(), lz4.sample(64, seed).unwrap());
    }
    // A snapshot keeps whole episodes; restored, the table reads the same.
    let stored: Vec<_> = lz4
        .episodes()
        .map(|(id, s)| (id, s.whole(), s.pinned, s.replica, s.kept_rows))
        .collect();
    let counts: Vec<_> = lz4
        .counts()
        .entries()
        .map(|(k, c)| (k.to_vec(), c))
        .collect();
    let restored = DemoTable::restore(config(0), counts, stored, lz4.next_id(), lz4.batches());
    restored.check_invariants().unwrap();
    let mut restored = restored;
    assert_eq!(restored.sample(64, 3).unwrap(), raw.sample(64, 3).unwrap());
    assert_eq!(restored.stats(), lz4_stats);
    raw.check_invariants().unwrap();
    lz4.check_invariants().unwrap();
}

#[test]
fn without_s_local_and_s_global_no_observation_is_counted() {
    let buffer1ep = |w1, w2| {
        DemoTable::new(DemosConfig {
            rank: Rank::OnePerLevel,
            w1,
            w2,
            ..DemosConfig::default()
        })
    };
    let (mut counted, mut uncounted) = (buffer1ep(0.1, 0.001), buffer1ep(0.0, 0.0));
    for e in varied_episodes() {
        counted.insert(vec![e.clone()], Origin::Online);
        uncounted.insert(vec![e], Origin::Online);
    }
    assert!(counted.stats().distinct_observations > 0);
    assert_eq!(uncounted.stats().distinct_observations, 0);
    assert!(uncounted.counts().is_empty());
    // Buffer_1ep keeps by return and length: the same episodes either way.
    assert_eq!(held(&counted), held(&uncounted));
    assert_eq!(
        counted.sample(32, 1).unwrap(),
        uncounted.sample(32, 1).unwrap()
    );
    uncounted.check_invariants().unwrap();
}
