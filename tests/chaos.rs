//! A sync run with faults ends where the same run without them does: `headstart train`
//! with an actor, the learner and the buffer server each SIGKILLed once mid-run (and
//! restarted by the service) writes the calm run's `weights_sha256` after every update, and
//! the calm run's demos-table size and training return (concurrent BC on the bundled bot
//! dataset, so the staged and committed online episodes matter). The short version of
//! `scripts/chaos.sh` (20+ random kills over hundreds of updates).

mod common;

use std::path::{Path, PathBuf};

use common::{Train, kill9, read_rows, scratch};
use serde_json::Value;

/// 2 actors x 2 envs, 64 frames per update, `updates` updates, concurrent BC.
fn write_config(dir: &Path, updates: u64) -> PathBuf {
    let dataset = common::workspace().join("data/O1Dlhb_bot.safetensors");
    let path = dir.join("run.toml");
    std::fs::write(
        &path,
        format!(
            r#"# chaos test run
name = "chaos-test"
reproduces = "test"
[env]
task = "O1Dlhb"
train_levels = {{ start = 0, count = 50 }}
[demos]
dataset = {dataset:?}
[learner]
concurrent = true
bc_batches = 1
bc_batch_size = 16
steps_per_update = 64
total_frames = {frames}
ppo = "minigrid"
epochs = 1
minibatches = 2
[actors]
count = 2
envs = 2
"#,
            dataset = dataset.display().to_string(),
            frames = updates * 64,
        ),
    )
    .unwrap();
    path
}

/// The columns a sync run's seed decides, per update.
fn columns(run_dir: &Path) -> Vec<Value> {
    read_rows(&run_dir.join("metrics.jsonl"))
        .into_iter()
        .filter(|r| r["event"] == "update")
        .map(|r| {
            serde_json::json!([
                r["update"],
                r["policy_version"],
                r["published"],
                r["frames"],
                r["weights_sha256"],
                r["demo_rows"],
                r["episodes_total"],
                r["return_mean100"],
            ])
        })
        .collect()
}

fn spawned_pid(train: &mut Train, role: &str) -> u32 {
    train.until_where("spawned", |v| v["role"] == role)["pid"]
        .as_u64()
        .unwrap() as u32
}

fn run_to_end(mut train: Train) {
    let stopped = train.until("stopped");
    assert_eq!(stopped["reason"], "total_frames", "{stopped}");
    assert!(train.child.wait().unwrap().success());
}

#[test]
fn killed_actor_learner_and_server_leave_the_weights_of_a_calm_run() {
    let dir = scratch("kills");
    let updates = 24;
    let config = write_config(&dir, updates);
    let calm_dir = dir.join("calm");
    let args = |run_dir: &Path| {
        vec![
            config.display().to_string(),
            "--run-dir".into(),
            run_dir.display().to_string(),
            "--transport".into(),
            "grpc".into(),
        ]
    };
    let spawn = |run_dir: &Path| {
        let args = args(run_dir);
        Train::spawn(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    run_to_end(spawn(&calm_dir));
    let calm = columns(&calm_dir);
    assert_eq!(calm.len() as u64, updates);

    let faulty_dir = dir.join("faulty");
    let mut train = spawn(&faulty_dir);
    let server = spawned_pid(&mut train, "buffer-server");
    let learner = spawned_pid(&mut train, "learner");
    let actor = train.until_where("spawned", |v| v["role"] == "actor" && v["actor_id"] == 1)["pid"]
        .as_u64()
        .unwrap() as u32;
    let until_update = |train: &mut Train, n: u64| {
        train.until_where("update", |v| v["row"]["update"].as_u64() >= Some(n));
    };
    // Mid-run, one after the other, each after the run went on from the previous one.
    until_update(&mut train, 4);
    kill9(actor);
    // The restarted actor takes its slots up from its state dir.
    let resumed = train.until_where("resumed", |v| v["role"] == "actor");
    assert_eq!(resumed["actor_id"], 1, "{resumed}");
    until_update(&mut train, 9);
    kill9(learner);
    train.until_where("resumed", |v| v["role"] == "learner");
    until_update(&mut train, 14);
    kill9(server);
    train.until_where("restarted", |v| v["role"] == "buffer-server");
    run_to_end(train);

    let faulty = columns(&faulty_dir);
    assert_eq!(faulty.len(), calm.len(), "{faulty:?}");
    for (calm_row, faulty_row) in calm.iter().zip(&faulty) {
        assert_eq!(calm_row, faulty_row, "first update that differs");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
