//! Bot demos and imported paper buffers, written as datasets, replay exactly; tampered
//! episodes are caught at the right step; the reference Python MiniGrid agrees.

use std::path::PathBuf;
use std::process::Command;

use headstart_envs::bot::{DEFAULT_MAX_STATES, DemoPolicy, replay_episode, run_episode};
use headstart_envs::minigrid::{ActionOrder, MiniGridEnv, RngKind, Task};
use headstart_proto::dataset::paper_buffer::read_paper_buffer;
use headstart_proto::dataset::{
    DatasetMetadata, DatasetReader, DatasetSource, DatasetWriter, EpisodeRef,
};
use rand::SeedableRng;
use rand_pcg::Pcg64;

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

fn temp_path(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bot_datasets");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn metadata(
    task: &Task,
    rng: RngKind,
    order: ActionOrder,
    source: DatasetSource,
) -> DatasetMetadata {
    DatasetMetadata {
        env_id: task.info.gym_id.to_owned(),
        rng_backend: rng.name().to_owned(),
        action_order: order.name().to_owned(),
        obs_shape: vec![7, 7, 3],
        num_actions: 7,
        source,
        source_detail: "test".to_owned(),
    }
}

/// Records `levels` with the bot (epsilon-noisy when `epsilon > 0`) into a dataset file.
fn bot_dataset(
    name: &str,
    task_id: &str,
    rng: RngKind,
    order: ActionOrder,
    levels: std::ops::Range<u64>,
    epsilon: f64,
) -> PathBuf {
    let task = Task::from_id(task_id).unwrap();
    let path = temp_path(name);
    let mut env = MiniGridEnv::new(task, rng, order);
    let mut writer =
        DatasetWriter::create(&path, metadata(&task, rng, order, DatasetSource::Bot)).unwrap();
    let mut action_rng = Pcg64::seed_from_u64(7);
    for seed in levels {
        let mut policy = DemoPolicy::Expert {
            epsilon,
            rng: &mut action_rng,
            max_states: DEFAULT_MAX_STATES,
        };
        let episode = run_episode(&mut env, seed, &mut policy).unwrap();
        writer
            .write_episode(EpisodeRef {
                level_seed: seed,
                obs: &episode.obs,
                actions: &episode.actions,
                rewards: &episode.rewards,
            })
            .unwrap();
    }
    writer.finish().unwrap();
    path
}

/// Replays every episode of a dataset; returns the index and step of each mismatch.
fn replay_all(path: &PathBuf) -> Vec<(usize, usize, String)> {
    let mut reader = DatasetReader::open(path).unwrap();
    let meta = reader.metadata().clone();
    let task = Task::from_id(&meta.env_id).unwrap();
    let mut env = MiniGridEnv::new(
        task,
        meta.rng_backend.parse().unwrap(),
        meta.action_order.parse().unwrap(),
    );
    let mut mismatches = Vec::new();
    for index in 0..reader.num_episodes() {
        let episode = reader.read_episode(index).unwrap();
        if let Some(m) = replay_episode(
            &mut env,
            episode.level_seed,
            &episode.obs,
            &episode.actions,
            &episode.rewards,
        )
        .unwrap()
        {
            mismatches.push((index, m.step, m.what));
        }
    }
    mismatches
}

#[test]
fn bot_dataset_verifies() {
    let path = bot_dataset(
        "o1_bot.safetensors",
        "O1Dlhb",
        RngKind::Numpy,
        ActionOrder::Upstream,
        0..8,
        0.0,
    );
    assert_eq!(replay_all(&path), vec![]);
    let path = bot_dataset(
        "mn7_paper.safetensors",
        "MN7S8",
        RngKind::Gym021,
        ActionOrder::Paper,
        100..104,
        0.0,
    );
    assert_eq!(replay_all(&path), vec![]);
}

#[test]
fn noisy_bot_dataset_verifies_and_is_deterministic() {
    let a = bot_dataset(
        "o2_noisy_a.safetensors",
        "O2Dlh",
        RngKind::Numpy,
        ActionOrder::Upstream,
        0..6,
        0.3,
    );
    let b = bot_dataset(
        "o2_noisy_b.safetensors",
        "O2Dlh",
        RngKind::Numpy,
        ActionOrder::Upstream,
        0..6,
        0.3,
    );
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "same seed, same file"
    );
    assert_eq!(replay_all(&a), vec![]);
    let noisy = DatasetReader::open(&a).unwrap();
    let clean = DatasetReader::open(bot_dataset(
        "o2_clean.safetensors",
        "O2Dlh",
        RngKind::Numpy,
        ActionOrder::Upstream,
        0..6,
        0.0,
    ))
    .unwrap();
    assert!(
        noisy.num_steps() > clean.num_steps(),
        "epsilon noise should lengthen episodes"
    );
}

#[test]
fn tampered_episodes_fail_at_the_tampered_step() {
    let task = Task::from_id("O1Dlhb").unwrap();
    let mut env = MiniGridEnv::new(task, RngKind::Numpy, ActionOrder::Upstream);
    let mut rng = Pcg64::seed_from_u64(0);
    let episode = run_episode(
        &mut env,
        3,
        &mut DemoPolicy::Expert {
            epsilon: 0.0,
            rng: &mut rng,
            max_states: DEFAULT_MAX_STATES,
        },
    )
    .unwrap();
    let len = episode.actions.len();

    let mut obs = episode.obs.clone();
    obs[5 * 147 + 40] ^= 1;
    let m = replay_episode(&mut env, 3, &obs, &episode.actions, &episode.rewards)
        .unwrap()
        .unwrap();
    assert_eq!(m.step, 5);
    assert!(m.what.contains("observation byte 40"), "{}", m.what);

    let mut rewards = episode.rewards.clone();
    rewards[len - 1] += 0.01;
    let m = replay_episode(&mut env, 3, &episode.obs, &episode.actions, &rewards)
        .unwrap()
        .unwrap();
    assert_eq!(m.step, len - 1);
    assert!(m.what.starts_with("reward"), "{}", m.what);

    let m = replay_episode(
        &mut env,
        3,
        &episode.obs[..(len - 1) * 147],
        &episode.actions[..len - 1],
        &episode.rewards[..len - 1],
    )
    .unwrap()
    .unwrap();
    assert_eq!(m.step, len - 2);
    assert!(m.what.contains("replayed one goes on"), "{}", m.what);

    // Wrong level: the very first observation differs.
    let m = replay_episode(
        &mut env,
        4,
        &episode.obs,
        &episode.actions,
        &episode.rewards,
    )
    .unwrap()
    .unwrap();
    assert_eq!(m.step, 0);
}

#[test]
fn imported_paper_buffer_verifies_with_the_right_returns() {
    // Built by scripts/python/datasets_minigrid.py paper-fixture from the reference Python
    // MiniGrid on the paper's gym021 levels 29..33 (see tests/fixtures/datasets/README.md).
    let fixture = workspace_root().join("tests/fixtures/datasets/O1Dlhb_paper_buffer.npy");
    let buffer = read_paper_buffer(&fixture).unwrap();
    assert_eq!(buffer.episodes.len(), 3);
    assert_eq!(
        buffer.partial.len(),
        1,
        "the fixture's last episode lost its first 3 rows"
    );
    let task = Task::from_id("O1Dlhb").unwrap();
    let path = temp_path("imported.safetensors");
    let mut writer = DatasetWriter::create(
        &path,
        metadata(
            &task,
            RngKind::Gym021,
            ActionOrder::Paper,
            DatasetSource::Import,
        ),
    )
    .unwrap();
    for episode in &buffer.episodes {
        writer.write_episode(EpisodeRef::from(episode)).unwrap();
    }
    writer.finish().unwrap();
    assert_eq!(replay_all(&path), vec![]);
    let reader = DatasetReader::open(&path).unwrap();
    assert_eq!(reader.level_seeds(), &[29, 30, 31]);
    for (index, episode) in buffer.episodes.iter().enumerate() {
        let len = reader.episode_lengths()[index] as f64;
        let optimal_formula = (1.0 - 0.9 * (len / 288.0)) as f32;
        assert_eq!(reader.returns()[index], optimal_formula, "episode {index}");
        assert_eq!(
            reader.returns()[index],
            episode.stored_return as f32,
            "episode {index}"
        );
    }
    // The same fixture read in the wrong action order no longer replays.
    let mut env = MiniGridEnv::new(task, RngKind::Gym021, ActionOrder::Upstream);
    let e = &buffer.episodes[0];
    assert!(
        replay_episode(&mut env, e.level_seed, &e.obs, &e.actions, &e.rewards)
            .unwrap()
            .is_some()
    );
}

#[test]
fn reference_python_minigrid_replays_bot_datasets() {
    let python = std::env::var_os("HEADSTART_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    assert!(
        python.exists(),
        "Python not found at {}: run scripts/setup.sh (or set HEADSTART_PYTHON)",
        python.display()
    );
    let script = workspace_root().join("scripts/python/datasets_minigrid.py");
    let datasets = [
        bot_dataset(
            "py_o1.safetensors",
            "O1Dlhb",
            RngKind::Numpy,
            ActionOrder::Upstream,
            0..5,
            0.2,
        ),
        bot_dataset(
            "py_o2.safetensors",
            "O2Dlh",
            RngKind::Gym021,
            ActionOrder::Paper,
            0..3,
            0.0,
        ),
        bot_dataset(
            "py_mn7.safetensors",
            "MN7S8",
            RngKind::Gym021,
            ActionOrder::Paper,
            0..3,
            0.1,
        ),
        bot_dataset(
            "py_doorkey.safetensors",
            "DoorKey-8x8",
            RngKind::Numpy,
            ActionOrder::Upstream,
            0..3,
            0.0,
        ),
    ];
    for path in datasets {
        let output = Command::new(&python)
            .arg(&script)
            .arg("replay")
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            output.status.success(),
            "python failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        assert_eq!(report["ok"], true, "{}: {report}", path.display());
        assert!(!report["episodes"].as_array().unwrap().is_empty());
    }
}
