//! A dataset written by the streaming writer reads back identically, through our reader
//! and through the independent `safetensors` crate.

use std::path::PathBuf;

use headstart_proto::dataset::{
    DatasetMetadata, DatasetReader, DatasetSource, DatasetWriter, EpisodeRef,
};

fn temp_path(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dataset_roundtrip");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn metadata() -> DatasetMetadata {
    DatasetMetadata {
        env_id: "MiniGrid-ObstructedMaze-1Dlhb-v0".to_owned(),
        rng_backend: "numpy".to_owned(),
        action_order: "upstream".to_owned(),
        obs_shape: vec![7, 7, 3],
        num_actions: 7,
        source: DatasetSource::Bot,
        source_detail: "test".to_owned(),
    }
}

/// Episode `e` of length `len`: every byte and action is a function of (e, step), so a
/// mix-up between episodes or steps shows.
fn episode(e: u8, len: usize) -> (Vec<u8>, Vec<u8>, Vec<f32>) {
    let obs = (0..len * 147)
        .map(|i| (i as u8).wrapping_mul(3).wrapping_add(e * 17))
        .collect();
    let actions = (0..len).map(|t| ((t + e as usize) % 7) as u8).collect();
    let mut rewards = vec![0.0; len];
    rewards[len - 1] = 0.5 + f32::from(e) / 10.0;
    (obs, actions, rewards)
}

#[test]
fn written_dataset_reads_back_identically() {
    let path = temp_path("three.safetensors");
    let episodes: Vec<_> = [(0u8, 5usize), (1, 1), (2, 12)]
        .iter()
        .map(|&(e, len)| (e, episode(e, len)))
        .collect();
    let mut writer = DatasetWriter::create(&path, metadata()).unwrap();
    for (e, (obs, actions, rewards)) in &episodes {
        writer
            .write_episode(EpisodeRef {
                level_seed: 1000 + u64::from(*e),
                obs,
                actions,
                rewards,
            })
            .unwrap();
    }
    let written = writer.finish().unwrap();
    assert_eq!((written.num_steps, written.num_episodes), (18, 3));
    assert_eq!(written.file_bytes, std::fs::metadata(&path).unwrap().len());

    let mut reader = DatasetReader::open(&path).unwrap();
    assert_eq!(reader.metadata(), &metadata());
    assert_eq!(reader.num_steps(), 18);
    assert_eq!(reader.episode_lengths(), &[5, 1, 12]);
    assert_eq!(reader.level_seeds(), &[1000, 1001, 1002]);
    assert_eq!(reader.returns(), &[0.5, 0.6, 0.7]);
    let mut all_obs = Vec::new();
    for (read, (e, (obs, actions, rewards))) in reader
        .episodes()
        .map(Result::unwrap)
        .collect::<Vec<_>>()
        .iter()
        .zip(&episodes)
    {
        assert_eq!(read.level_seed, 1000 + u64::from(*e));
        assert_eq!(&read.obs, obs);
        assert_eq!(&read.actions, actions);
        assert_eq!(&read.rewards, rewards);
        all_obs.extend_from_slice(obs);
    }
    assert_eq!(reader.read_all_obs().unwrap(), all_obs);
    // Random access after iteration still finds the right bytes.
    assert_eq!(reader.read_episode(1).unwrap().obs, episodes[1].1.0);
}

#[test]
fn safetensors_crate_reads_our_file() {
    let path = temp_path("crate.safetensors");
    let (obs, actions, rewards) = episode(3, 4);
    let mut writer = DatasetWriter::create(&path, metadata()).unwrap();
    writer
        .write_episode(EpisodeRef {
            level_seed: u64::MAX - 1,
            obs: &obs,
            actions: &actions,
            rewards: &rewards,
        })
        .unwrap();
    writer.finish().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let tensors = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let obs_view = tensors.tensor("obs").unwrap();
    assert_eq!(obs_view.dtype(), safetensors::Dtype::U8);
    assert_eq!(obs_view.shape(), &[4, 7, 7, 3]);
    assert_eq!(obs_view.data(), &obs[..]);
    assert_eq!(tensors.tensor("actions").unwrap().data(), &actions[..]);
    let seeds = tensors.tensor("level_seeds").unwrap();
    assert_eq!(seeds.dtype(), safetensors::Dtype::U64);
    assert_eq!(seeds.data(), &(u64::MAX - 1).to_le_bytes());
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = header.metadata().as_ref().unwrap();
    assert_eq!(meta["format"], "headstart-demos");
    assert_eq!(meta["format_version"], "1");
    assert_eq!(meta["obs_shape"], "[7,7,3]");
    assert_eq!(meta["source"], "bot");
}

#[test]
fn empty_dataset_is_valid() {
    let path = temp_path("empty.safetensors");
    DatasetWriter::create(&path, metadata())
        .unwrap()
        .finish()
        .unwrap();
    let reader = DatasetReader::open(&path).unwrap();
    assert_eq!((reader.num_steps(), reader.num_episodes()), (0, 0));
}

#[test]
fn unfinished_writer_leaves_no_file() {
    let path = temp_path("abandoned.safetensors");
    let _ = std::fs::remove_file(&path);
    {
        let mut writer = DatasetWriter::create(&path, metadata()).unwrap();
        let (obs, actions, rewards) = episode(0, 2);
        writer
            .write_episode(EpisodeRef {
                level_seed: 0,
                obs: &obs,
                actions: &actions,
                rewards: &rewards,
            })
            .unwrap();
    }
    assert!(!path.exists());
    let leftovers: Vec<_> = std::fs::read_dir(path.parent().unwrap())
        .unwrap()
        .filter_map(|entry| entry.ok())
        .filter(|entry| entry.file_name().to_string_lossy().contains("abandoned"))
        .collect();
    assert!(
        leftovers.is_empty(),
        "temporary files left behind: {leftovers:?}"
    );
}

#[test]
fn writer_rejects_malformed_episodes_without_writing_them() {
    let path = temp_path("rejects.safetensors");
    let mut writer = DatasetWriter::create(&path, metadata()).unwrap();
    let (obs, actions, rewards) = episode(0, 3);
    let cases: [(EpisodeRef, &str); 4] = [
        (
            EpisodeRef {
                level_seed: 0,
                obs: &obs[..147],
                actions: &actions,
                rewards: &rewards,
            },
            "147 observation bytes for 3 steps",
        ),
        (
            EpisodeRef {
                level_seed: 0,
                obs: &obs,
                actions: &actions,
                rewards: &rewards[..2],
            },
            "2 rewards for 3 actions",
        ),
        (
            EpisodeRef {
                level_seed: 0,
                obs: &[],
                actions: &[],
                rewards: &[],
            },
            "at least one step",
        ),
        (
            EpisodeRef {
                level_seed: 0,
                obs: &obs,
                actions: &[0, 7, 1],
                rewards: &rewards,
            },
            "action 7 at step 1",
        ),
    ];
    for (bad, message) in cases {
        let error = writer.write_episode(bad).unwrap_err().to_string();
        assert!(
            error.contains(message) && error.contains("rejects.safetensors"),
            "{error}"
        );
    }
    assert_eq!(writer.num_episodes(), 0);
    writer
        .write_episode(EpisodeRef {
            level_seed: 9,
            obs: &obs,
            actions: &actions,
            rewards: &rewards,
        })
        .unwrap();
    writer.finish().unwrap();
    assert_eq!(DatasetReader::open(&path).unwrap().level_seeds(), &[9]);
}

#[test]
fn create_in_missing_directory_names_the_requested_file() {
    let path = temp_path("no_such_dir").join("out.safetensors");
    let message = match DatasetWriter::create(&path, metadata()) {
        Ok(_) => panic!("created a dataset in a missing directory"),
        Err(error) => error.to_string(),
    };
    assert!(message.contains("no_such_dir/out.safetensors"), "{message}");
}
