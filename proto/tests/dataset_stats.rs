//! `demos stats` numbers against a hand computation.

use headstart_proto::dataset::{LengthBin, compute_stats};

#[test]
fn stats_match_hand_computation() {
    // 5 episodes on 3 levels (7 twice, 9 twice, 4 once), lengths 10, 20, 30, 40, 100,
    // returns 0.5, 0, 0.75, 1, 0 (three successes).
    let lengths = [10, 20, 30, 40, 100];
    let seeds = [7, 9, 7, 4, 9];
    let returns = [0.5, 0.0, 0.75, 1.0, 0.0];
    let stats = compute_stats(&lengths, &seeds, &returns);
    assert_eq!(stats.episodes, 5);
    assert_eq!(stats.steps, 200);
    assert_eq!(stats.levels, 3);
    assert!((stats.trajectories_per_level - 5.0 / 3.0).abs() < 1e-12);
    assert_eq!(stats.mean_length, 40.0);
    assert!((stats.mean_return - 2.25 / 5.0).abs() < 1e-12);
    assert_eq!(stats.success_rate, 0.6);
    assert_eq!((stats.min_length, stats.max_length), (10, 100));
    // span 10..=100 is 91 values -> width ceil(91/10) = 10 -> bins 10-19, 20-29, ..., 100-100.
    let bins: Vec<(u32, u32, u64)> = stats
        .length_histogram
        .iter()
        .map(|b| (b.min_length, b.max_length, b.episodes))
        .collect();
    assert_eq!(bins.len(), 10);
    assert_eq!(bins[0], (10, 19, 1));
    assert_eq!(bins[1], (20, 29, 1));
    assert_eq!(bins[2], (30, 39, 1));
    assert_eq!(bins[3], (40, 49, 1));
    assert_eq!(bins[9], (100, 100, 1));
    assert_eq!(bins.iter().map(|b| b.2).sum::<u64>(), 5);
}

#[test]
fn single_length_gives_one_bin_and_empty_gives_zeros() {
    let stats = compute_stats(&[25, 25], &[1, 1], &[0.9, 0.9]);
    assert_eq!(
        stats.length_histogram,
        vec![LengthBin {
            min_length: 25,
            max_length: 25,
            episodes: 2
        }]
    );
    assert_eq!(stats.trajectories_per_level, 2.0);
    let empty = compute_stats(&[], &[], &[]);
    assert_eq!(
        (
            empty.episodes,
            empty.levels,
            empty.mean_length,
            empty.success_rate
        ),
        (0, 0, 0.0, 0.0)
    );
    assert!(empty.length_histogram.is_empty());
}

#[test]
fn low_data_subsets_take_one_trajectory_per_level() {
    // The collected MN12S10 90% buffer opens with levels 5461, 9702, 8274, 5461 (again),
    // 5474: four levels take episodes 0, 1, 2 and 4, not the first four episodes.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/paper/MN12S10_90.safetensors");
    let reader = headstart_proto::dataset::DatasetReader::open(&path).unwrap();
    assert_eq!(&reader.level_seeds()[..5], &[5461, 9702, 8274, 5461, 5474]);
    assert_eq!(reader.one_per_level(4), Some(vec![0, 1, 2, 4]));
    let picked = reader.one_per_level(20).unwrap();
    let levels: std::collections::HashSet<u64> =
        picked.iter().map(|&i| reader.level_seeds()[i]).collect();
    assert_eq!(levels.len(), 20);
    let all_levels: std::collections::HashSet<&u64> = reader.level_seeds().iter().collect();
    assert_eq!(reader.one_per_level(all_levels.len() + 1), None);
    // Chosen levels: the first episode of each, in the order asked; a missing level is named.
    assert_eq!(reader.one_per_listed_level(&[5474, 5461]), Ok(vec![4, 0]));
    let absent = (0..).find(|seed| !all_levels.contains(seed)).unwrap();
    use headstart_proto::dataset::ListedLevelError;
    assert_eq!(
        reader.one_per_listed_level(&[5461, absent]),
        Err(ListedLevelError::Missing(absent))
    );
    assert_eq!(
        reader.one_per_listed_level(&[5461, 5474, 5461]),
        Err(ListedLevelError::Twice(5461))
    );
}
