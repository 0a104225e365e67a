//! `headstart train CONFIG` as a service, as a real process tree: it spawns a buffer server,
//! a learner and actors (this executable), writes the run folder, and stops everything.
//! Covers a run to `total_frames` (metrics rows, curve.png, resolved config, no child left
//! running), `kill -9` of an actor mid-run (it is restarted, frames keep advancing),
//! `headstart status --json` against the live server, and a clean stop on SIGTERM.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{EXE, Train, read_rows, scratch, still_running};
use serde_json::Value;

/// DoorKey-5x5, PPO only, 2 actors x 2 envs, 256 frames per update.
fn write_config(dir: &Path, total_frames: u64) -> PathBuf {
    let path = dir.join("run.toml");
    std::fs::write(
        &path,
        format!(
            r#"# test run
name = "train-test"
reproduces = "test"
[env]
task = "DoorKey-5x5"
train_levels = {{ start = 0, count = 100 }}
[learner]
steps_per_update = 256
total_frames = {total_frames}
ppo = "minigrid"
[actors]
count = 2
envs = 2
"#
        ),
    )
    .unwrap();
    path
}

#[test]
fn a_run_to_total_frames_leaves_its_folder_and_no_process() {
    let dir = scratch("full");
    let config = write_config(&dir, 2048);
    let run_dir = dir.join("run");
    let mut train = Train::spawn(&[
        config.to_str().unwrap(),
        "learner.seed=4",
        "--run-dir",
        run_dir.to_str().unwrap(),
    ]);
    let stopped = train.until("stopped");
    assert_eq!(stopped["reason"], "total_frames", "{stopped}");
    assert_eq!(stopped["frames"], 2048);
    assert!(train.child.wait().unwrap().success());
    // Buffer server, learner and 2 actors, all gone.
    assert_eq!(train.pids.len(), 4, "{:?}", train.pids);
    for &pid in &train.pids {
        assert!(!still_running(pid), "child {pid} is still running");
    }

    let rows = read_rows(&run_dir.join("metrics.jsonl"));
    assert_eq!(rows.len(), 8);
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row["update"], i as u64 + 1);
        assert_eq!(row["frames"], 256 * (i as u64 + 1));
        assert_eq!(row["chunks"], 2, "{row}");
        assert!(row["actors_alive"].as_u64().unwrap() <= 2);
        assert!(row["demo_rows"].is_u64());
        // Sync mode: the actors collected this batch with the very policy the update starts
        // from, so the first minibatch's KL is float noise (candle's batched forward on the
        // actors against the learner's fused one).
        let behaviour_kl = row["behaviour_kl"].as_f64().unwrap();
        assert!(behaviour_kl.abs() < 1e-5, "{row}");
        // A mean only over a full window of 100 finished episodes.
        let in_window = row["episodes_in_window"].as_u64().unwrap();
        assert_eq!(row["return_mean100"].is_f64(), in_window == 100, "{row}");
        assert!(
            row["episodes_total"].as_u64().unwrap() >= in_window,
            "{row}"
        );
    }
    let png = std::fs::read(run_dir.join("curve.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    tensorboard_scalars_equal_the_rows(&run_dir, &rows);
    let resolved_text = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    // The transport is recorded as a comment, so the file still loads as a config.
    assert!(
        resolved_text.starts_with("# transport = shm (shm://headstart-"),
        "{resolved_text}"
    );
    let resolved: toml::Table = resolved_text.parse().unwrap();
    assert_eq!(resolved["env"]["task"].as_str(), Some("DoorKey-5x5"));
    assert_eq!(resolved["learner"]["seed"].as_integer(), Some(4));
    assert_eq!(resolved["actors"]["count"].as_integer(), Some(2));

    // `headstart plot` redraws the curve from metrics.jsonl; a folder without one is refused.
    std::fs::remove_file(run_dir.join("curve.png")).unwrap();
    let out = Command::new(EXE)
        .args(["plot", run_dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let printed: Value = serde_json::from_slice(&out.stdout).unwrap();
    // One point per row with a full window (none in this short run).
    let full = rows.iter().filter(|r| r["return_mean100"].is_f64()).count();
    assert_eq!(printed["points"], full as u64);
    let png = std::fs::read(run_dir.join("curve.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let out = Command::new(EXE)
        .args(["plot", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
}

#[test]
fn a_killed_actor_is_restarted_and_training_goes_on_until_sigterm() {
    let dir = scratch("kill");
    let config = write_config(&dir, 256_000);
    let run_dir = dir.join("run");
    let mut train = Train::spawn(&[
        config.to_str().unwrap(),
        "--run-dir",
        run_dir.to_str().unwrap(),
    ]);
    let server = train.until("spawned");
    assert_eq!(server["role"], "buffer-server");
    let grpc = server["grpc"].as_str().unwrap().to_owned();
    let mut victim = None;
    while victim.is_none() {
        let spawned = train.until("spawned");
        if spawned["actor_id"] == 1 {
            victim = spawned["pid"].as_u64();
        }
    }
    let frames_at = |row: &Value| row["row"]["frames"].as_u64().unwrap();
    let mut before = 0;
    for _ in 0..2 {
        before = frames_at(&train.until("update"));
    }
    // SAFETY: plain syscall on a process this test saw spawned.
    unsafe {
        libc::kill(victim.unwrap() as libc::pid_t, libc::SIGKILL);
    }
    let restarted = train.until("restarted");
    assert_eq!(restarted["actor_id"], 1);
    let respawned = train.until("spawned");
    assert_eq!(respawned["actor_id"], 1);
    // Training goes on: at least 4 more updates, frames advancing each time.
    let mut last = before;
    for _ in 0..4 {
        let frames = frames_at(&train.until("update"));
        assert!(frames > last, "{frames} after {last}");
        last = frames;
    }

    let status = Command::new(EXE)
        .args(["status", "--server", &grpc, "--json"])
        .output()
        .unwrap();
    assert!(status.status.success());
    let status: Value = serde_json::from_slice(&status.stdout).unwrap();
    for key in [
        "frames",
        "version",
        "actors_alive",
        "episodes_in_window",
        "episodes_total",
    ] {
        assert!(status[key].is_number(), "{key} in {status}");
    }
    let in_window = status["episodes_in_window"].as_u64().unwrap();
    assert_eq!(
        status["return_mean100"].is_number(),
        in_window == 100,
        "{status}"
    );
    assert!(status["version"].as_u64().unwrap() >= 6, "{status}");

    train.signal(libc::SIGTERM);
    let stopped = train.until("stopped");
    assert_eq!(stopped["reason"], "signal", "{stopped}");
    assert!(train.child.wait().unwrap().success());
    assert_eq!(train.pids.len(), 5, "{:?}", train.pids);
    for &pid in &train.pids {
        assert!(!still_running(pid), "child {pid} is still running");
    }
    assert!(run_dir.join("curve.png").is_file());
    assert!(read_rows(&run_dir.join("metrics.jsonl")).len() >= 6);
}

#[test]
fn bad_configs_and_overrides_exit_with_code_2() {
    let dir = scratch("bad");
    let config = write_config(&dir, 2048);
    for args in [
        vec![config.to_str().unwrap(), "actors.count=3"],
        vec![config.to_str().unwrap(), "learner.total_framez=1"],
        vec!["/nonexistent/run.toml"],
        vec!["--serial"],
        vec!["--task", "DoorKey-5x5"],
        vec![config.to_str().unwrap(), "--listen", "nowhere"],
    ] {
        let out = Command::new(EXE)
            .arg("train")
            .args(&args)
            .args(["--run-dir", dir.join("never").to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {out:?}");
    }
    assert!(!dir.join("never").exists());
    let out = Command::new(EXE)
        .args(["status", "--server", "nohost", "--json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
}

/// The weights published after each update of a finished run.
fn weights_sequence(config: &Path, run_dir: &Path, overrides: &[&str]) -> Vec<String> {
    let mut train = Train::spawn(
        &[
            &[
                config.to_str().unwrap(),
                "--run-dir",
                run_dir.to_str().unwrap(),
            ][..],
            overrides,
        ]
        .concat(),
    );
    assert_eq!(train.until("stopped")["reason"], "total_frames");
    assert!(train.child.wait().unwrap().success());
    read_rows(&run_dir.join("metrics.jsonl"))
        .iter()
        .map(|row| row["weights_sha256"].as_str().unwrap().to_owned())
        .collect()
}

/// Sync PPO (no BC) is bit-identical run to run and across actor splits of the same global
/// env slots: rollout batches are ordered by (actor, slot) and every slot's levels and
/// actions derive from the run seed and its global slot.
#[test]
fn ppo_only_runs_are_bit_identical_across_actor_splits() {
    let dir = scratch("determinism");
    let config = write_config(&dir, 1024);
    let first = weights_sequence(&config, &dir.join("a"), &[]);
    assert_eq!(first.len(), 4);
    // The default uplink is shm; the same run over gRPC trains on the same batches.
    assert_eq!(
        first,
        weights_sequence(&config, &dir.join("b"), &["--transport", "grpc"])
    );
    let header = std::fs::read_to_string(dir.join("b/config.toml")).unwrap();
    assert!(header.starts_with("# transport = grpc"), "{header}");
    let split = weights_sequence(
        &config,
        &dir.join("c"),
        &["actors.count=1", "actors.envs=4"],
    );
    assert_eq!(first, split);
    let reseeded = weights_sequence(&config, &dir.join("d"), &["actors.seed=9"]);
    assert_ne!(first[1..], reseeded[1..]);
}

/// The default job's first 20 updates without pre-training (random-policy O1Dlhb episodes
/// run to their 288-step limit, so the window fills only after ~14 updates).
fn window_run(run_dir: &Path, extra: &[&str]) -> (Value, Vec<Value>) {
    let mut args = vec![
        "learner.pretrain_steps=0",
        "learner.total_frames=40960",
        "--run-dir",
        run_dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let mut train = Train::spawn(&args);
    let stopped = train.until("stopped");
    assert!(train.child.wait().unwrap().success());
    (stopped, read_rows(&run_dir.join("metrics.jsonl")))
}

/// `return_mean100` is null until 100 training episodes have finished, so a target the
/// first few (short, lucky) episodes would meet cannot stop a run; the window's columns
/// repeat run to run in sync mode.
#[test]
fn a_run_stops_only_on_a_full_window_and_its_window_repeats() {
    let dir = scratch("window");
    // Any full window meets a target of 0: the run stops at the first one, not before.
    let (stopped, rows) = window_run(&dir.join("target"), &["--target-return", "0"]);
    assert_eq!(stopped["reason"], "target_return", "{stopped}");
    let (last, before) = rows.split_last().unwrap();
    assert_eq!(last["episodes_in_window"], 100, "{last}");
    assert!(last["return_mean100"].is_f64(), "{last}");
    assert!(
        !before.is_empty(),
        "the first update cannot hold 100 finished episodes"
    );
    for row in before {
        assert!(row["return_mean100"].is_null(), "{row}");
        assert!(row["episodes_in_window"].as_u64().unwrap() < 100, "{row}");
    }
    assert_eq!(stopped["episodes_in_window"], 100, "{stopped}");

    let columns = |rows: &[Value]| -> Vec<(Value, Value, Value)> {
        rows.iter()
            .map(|r| {
                (
                    r["return_mean100"].clone(),
                    r["episodes_in_window"].clone(),
                    r["episodes_total"].clone(),
                )
            })
            .collect()
    };
    // With an evaluator: every version plays the same test episodes, so a version's test
    // return repeats too (which versions a row shows depends on timing).
    let evaluator = [
        "--target-return",
        "5",
        "env.test_levels={ start = 20000, count = 50 }",
        "actors.eval_episodes=2",
    ];
    let (_, first) = window_run(&dir.join("a"), &evaluator);
    let (_, second) = window_run(&dir.join("b"), &evaluator);
    assert_eq!(first.len(), 20);
    assert!(
        first.last().unwrap()["return_mean100"].is_f64(),
        "the window filled"
    );
    assert_eq!(columns(&first), columns(&second));
    let tests = |rows: &[Value]| -> std::collections::BTreeMap<u64, f64> {
        rows.iter()
            .filter_map(|r| {
                Some((
                    r["test_policy_version"].as_u64()?,
                    r["test_return"].as_f64()?,
                ))
            })
            .collect()
    };
    let (a, b) = (tests(&first), tests(&second));
    assert!(!a.is_empty() && !b.is_empty(), "the evaluator reported");
    let common: Vec<u64> = a.keys().filter(|v| b.contains_key(v)).copied().collect();
    eprintln!("versions evaluated in both runs: {common:?}");
    for version in common {
        assert_eq!(a[&version], b[&version], "test return of version {version}");
    }
}

/// The run's TensorBoard event files, read by TensorBoard's own loader, hold each row's
/// scalars at its frame count, equal (as f32) to `metrics.jsonl`'s values.
fn tensorboard_scalars_equal_the_rows(run_dir: &Path, rows: &[Value]) {
    let out = Command::new(common::python())
        .arg(common::workspace().join("scripts/python/tensorboard_read.py"))
        .arg(run_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let mut read = std::collections::BTreeMap::new();
    for line in String::from_utf8(out.stdout).unwrap().lines() {
        let scalar: Value = serde_json::from_str(line).unwrap();
        let key = (
            scalar["tag"].as_str().unwrap().to_owned(),
            scalar["step"].as_u64().unwrap(),
        );
        // As f32 on both sides: serde_json's float parsing may miss by an ulp of f64.
        let value = scalar["value"].as_f64().unwrap() as f32;
        assert!(read.insert(key, value).is_none(), "{line}");
    }
    let mut wanted = std::collections::BTreeMap::new();
    for row in rows {
        let step = row["frames"].as_u64().unwrap();
        for (tag, key) in [
            ("loss/policy", &row["policy_loss"]),
            ("loss/value", &row["value_loss"]),
            ("loss/entropy", &row["entropy"]),
            ("loss/bc", &row["bc_loss"]),
            ("perf/fps", &row["fps"]),
            ("demos/rows", &row["demo_rows"]),
            ("train/episodes_total", &row["episodes_total"]),
            ("train/return_mean100", &row["return_mean100"]),
            ("perf/phase_ms_ppo", &row["phase_ms"]["ppo"]),
        ] {
            if let Some(value) = key.as_f64() {
                wanted.insert((tag.to_owned(), step), value as f32);
            }
        }
    }
    assert!(!wanted.is_empty());
    for (key, value) in &wanted {
        assert_eq!(read.get(key), Some(value), "{key:?}");
    }
    // Nothing the rows do not have: every tag read at a step the rows have.
    let steps: std::collections::BTreeSet<u64> = wanted.keys().map(|(_, s)| *s).collect();
    assert!(
        read.keys().all(|(_, step)| steps.contains(step)),
        "{read:?}"
    );
}
