//! Python reads our datasets with `safetensors.numpy.load_file` (the documented way).
//! Needs the project venv (`scripts/setup.sh`); `HEADSTART_PYTHON` overrides its path.

use std::path::PathBuf;
use std::process::Command;

use headstart_proto::dataset::{DatasetMetadata, DatasetSource, DatasetWriter, EpisodeRef};

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

fn python() -> PathBuf {
    let path = std::env::var_os("HEADSTART_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    assert!(
        path.exists(),
        "Python not found at {}: run scripts/setup.sh (or set HEADSTART_PYTHON)",
        path.display()
    );
    path
}

#[test]
fn python_loads_dataset_with_safetensors_numpy() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dataset_python");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("for_python.safetensors");
    let meta = DatasetMetadata {
        env_id: "MiniGrid-MultiRoom-N7-S8-v0".to_owned(),
        rng_backend: "numpy".to_owned(),
        action_order: "upstream".to_owned(),
        obs_shape: vec![7, 7, 3],
        num_actions: 7,
        source: DatasetSource::Bot,
        source_detail: "python test".to_owned(),
    };
    let mut writer = DatasetWriter::create(&path, meta).unwrap();
    // Odd lengths make the f32/u32/u64 columns start at unaligned offsets; Python must cope.
    let mut obs_sum = 0u64;
    let mut first_obs = Vec::new();
    for (seed, len) in [(3u64, 3usize), (1u64 << 40, 1)] {
        let obs: Vec<u8> = (0..len * 147).map(|i| (i * 7 % 251) as u8).collect();
        obs_sum += obs.iter().map(|&b| u64::from(b)).sum::<u64>();
        if first_obs.is_empty() {
            first_obs = obs[..147].to_vec();
        }
        let actions: Vec<u8> = (0..len as u8).collect();
        let mut rewards = vec![0.0f32; len];
        rewards[len - 1] = 0.625;
        writer
            .write_episode(EpisodeRef {
                level_seed: seed,
                obs: &obs,
                actions: &actions,
                rewards: &rewards,
            })
            .unwrap();
    }
    writer.finish().unwrap();

    let script = workspace_root().join("scripts/python/datasets_check_load.py");
    let output = Command::new(python())
        .arg(&script)
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(report["metadata"]["env_id"], "MiniGrid-MultiRoom-N7-S8-v0");
    assert_eq!(report["metadata"]["obs_shape"], "[7,7,3]");
    assert_eq!(report["shapes"]["obs"], serde_json::json!([4, 7, 7, 3]));
    assert_eq!(report["dtypes"]["obs"], "uint8");
    assert_eq!(report["dtypes"]["rewards"], "float32");
    assert_eq!(report["dtypes"]["episode_lengths"], "uint32");
    assert_eq!(report["dtypes"]["level_seeds"], "uint64");
    assert_eq!(report["level_seeds"], serde_json::json!([3, 1u64 << 40]));
    assert_eq!(report["returns"], serde_json::json!([0.625, 0.625]));
    assert_eq!(report["actions"], serde_json::json!([0, 1, 2, 0]));
    assert_eq!(report["obs_sum"], obs_sum);
    assert_eq!(
        report["first_episode_obs0_flat"],
        serde_json::json!(first_obs)
    );
    assert_eq!(report["reward_sums_match"], true);
}
