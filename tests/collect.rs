//! `headstart collect`: a RAPID run (no dataset, the table filled by the agent's own ranked
//! episodes) that exports its demos table the first time the full-window training return
//! exceeds each threshold. The datasets replay against the env, carry their provenance,
//! and repeat run to run (sync mode); a threshold never reached is reported.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{EXE, Train, read_rows};
use headstart_proto::dataset::DatasetReader;
use serde_json::Value;

/// Empty-5x5 (random episodes often reach the goal), 2 actors x 4 envs, 512 frames per
/// update, 32 updates; BC 5 x 64 on the online table.
fn write_config(dir: &Path) -> PathBuf {
    let path = dir.join("rapid.toml");
    std::fs::write(
        &path,
        r#"# RAPID test run
name = "rapid-test"
reproduces = "test"
[env]
task = "Empty-5x5"
train_levels = { start = 0, count = 100 }
[demos]
capacity = 2000
row_truncation = true
tie_break = "longevity"
[learner]
concurrent = true
bc_batch_size = 64
steps_per_update = 512
total_frames = 16384
ppo = "minigrid"
[actors]
count = 2
envs = 4
"#,
    )
    .unwrap();
    path
}

/// Runs a collection into `out` (with `extra` flags); returns the final `stopped` line and
/// the metrics rows.
fn collect(dir: &Path, out: &Path, extra: &[&str]) -> (Value, Vec<Value>) {
    std::fs::create_dir_all(dir).unwrap();
    let config = write_config(dir);
    let run_dir = dir.join("run");
    let mut run = Train::spawn_command(
        "collect",
        &[
            config.to_str().unwrap(),
            "--thresholds",
            "0,0.99",
            "--out-dir",
            out.to_str().unwrap(),
            "--run-dir",
            run_dir.to_str().unwrap(),
        ]
        .into_iter()
        .chain(extra.iter().copied())
        .collect::<Vec<_>>(),
    );
    let stopped = run.until("stopped");
    assert!(run.child.wait().unwrap().success());
    (stopped, read_rows(&run_dir.join("metrics.jsonl")))
}

#[test]
fn collect_exports_the_table_at_each_threshold_reached() {
    let dir = common::scratch("thresholds");
    let out = dir.join("data");
    let (stopped, rows) = collect(&dir.join("a"), &out, &[]);
    // 0.99 is out of reach on Empty-5x5 (at least 4 steps: return <= 0.964).
    assert_eq!(stopped["reason"], "total_frames", "{stopped}");
    let collected = stopped["collected"].as_array().unwrap();
    assert_eq!(collected.len(), 1, "{stopped}");
    let event = &collected[0];
    assert_eq!(event["threshold"], 0.0);
    // Exported at the first row with a full window (any full window's mean exceeds 0 here).
    let first_full = rows
        .iter()
        .find(|r| r["return_mean100"].as_f64().is_some_and(|m| m > 0.0))
        .unwrap();
    assert_eq!(event["update"], first_full["update"], "{event}");
    let file = out.join("MiniGrid-Empty-5x5-v0_ret0.safetensors");
    assert_eq!(event["file"], file.display().to_string());
    assert!(
        !out.join("MiniGrid-Empty-5x5-v0_ret0.99.safetensors")
            .exists()
    );

    // The table as a dataset: within capacity, online episodes that replay exactly.
    let reader = DatasetReader::open(&file).unwrap();
    assert_eq!(reader.metadata().source.as_str(), "online");
    assert_eq!(
        reader.num_episodes() as u64,
        event["episodes"].as_u64().unwrap()
    );
    assert!(event["rows"].as_u64().unwrap() <= 2000, "{event}");
    let provenance: Value = serde_json::from_str(&reader.metadata().source_detail).unwrap();
    assert_eq!(provenance["threshold"], 0.0);
    assert_eq!(provenance["update"], event["update"]);
    assert_eq!(provenance["config"], "rapid-test");
    assert!(provenance["command"].as_str().unwrap().contains("collect"));
    assert!(provenance["commit"].is_string());
    let verify = Command::new(EXE)
        .args(["demos", "verify", file.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(
        verify.status.success(),
        "{}",
        String::from_utf8_lossy(&verify.stderr)
    );
    let verdict: Value = serde_json::from_slice(&verify.stdout).unwrap();
    assert_eq!(verdict["ok"], true, "{verdict}");

    // The same config and seed collects the same table, here with TLS between the roles
    // (certificates made for the run in its run dir).
    let again = dir.join("data-again");
    collect(&dir.join("b"), &again, &["--tls", "auto"]);
    assert!(dir.join("b/run/tls/ca.pem").exists());
    let episodes = |path: &Path| -> Vec<_> {
        let mut reader = DatasetReader::open(path).unwrap();
        reader.episodes().map(|e| e.unwrap()).collect()
    };
    assert_eq!(
        episodes(&file),
        episodes(&again.join("MiniGrid-Empty-5x5-v0_ret0.safetensors"))
    );
}

#[test]
fn collect_refuses_a_run_that_is_not_rapid() {
    let output = Command::new(EXE)
        .args(["collect", "configs/ppo-o1dlhb.toml"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("learner.concurrent"), "{stderr}");
}
