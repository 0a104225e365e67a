//! Faults in a `headstart train` service run, as a real process tree: `kill -9` of the
//! learner (it is restarted, resumes from its checkpoint in the run dir, and the update
//! rows continue from there) and of the buffer server (it is restarted on the same data dir
//! and port, keeps its demos table, and the learner and actors reconnect); the run goes on
//! and stops cleanly either way. (`tests/chaos.rs`: the same kills leave the weights of a
//! run without them.) The learner run also has an evaluator, whose test return
//! reaches the learner's `metrics.jsonl` rows.

mod common;

use std::path::{Path, PathBuf};

use common::{Train, kill9, read_rows, scratch, status, still_running};
use serde_json::Value;

/// A run of `task` that never reaches its frame budget: 2 actors x 2 envs, 1,024 frames per
/// update, one minibatch epoch (small updates, so faults land mid-run, not mid-test).
fn write_config(dir: &Path, task: &str, extra: &str) -> PathBuf {
    let path = dir.join("run.toml");
    std::fs::write(
        &path,
        format!(
            r#"# fault test run
name = "faults-test"
reproduces = "test"
[env]
task = "{task}"
train_levels = {{ start = 0, count = 100 }}
{extra}
[learner]
steps_per_update = 1024
total_frames = 100_000_000
ppo = "minigrid"
epochs = 1
minibatches = 4
[actors]
count = 2
envs = 2
"#
        ),
    )
    .unwrap();
    path
}

fn spawned_pid(train: &mut Train, role: &str) -> u32 {
    train.until_where("spawned", |v| v["role"] == role)["pid"]
        .as_u64()
        .unwrap() as u32
}

fn row(update: &Value) -> &Value {
    &update["row"]
}

/// SIGTERM to the service: a clean stop, no child left.
fn stop(mut train: Train) {
    train.signal(libc::SIGTERM);
    let stopped = train.until("stopped");
    assert_eq!(stopped["reason"], "signal", "{stopped}");
    assert!(train.child.wait().unwrap().success());
    for &pid in &train.pids {
        assert!(!still_running(pid), "child {pid} is still running");
    }
}

/// metrics.jsonl: one row per update, 1, 2, 3, ... (none lost, none twice across the
/// restart), frames growing, published versions growing.
fn check_rows(run_dir: &Path) -> Vec<Value> {
    let rows = read_rows(&run_dir.join("metrics.jsonl"));
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["update"], i as u64 + 1, "row {i}: {r}");
        if i > 0 {
            let before = &rows[i - 1];
            assert!(r["frames"].as_u64() > before["frames"].as_u64(), "{r}");
            assert!(
                r["published"].as_u64() > before["published"].as_u64(),
                "{r}"
            );
        }
        assert!(r["policy_lag_max"].as_u64().is_some(), "{r}");
        assert!(r["policy_lag_avg"].as_f64().is_some(), "{r}");
    }
    rows
}

#[test]
fn a_killed_learner_resumes_from_its_checkpoint_and_the_run_goes_on() {
    let dir = scratch("learner");
    // With an evaluator on held-out levels, one episode per version.
    let config = write_config(
        &dir,
        "Empty-5x5",
        "test_levels = { start = 1000, count = 10 }",
    );
    std::fs::write(
        &config,
        std::fs::read_to_string(&config).unwrap() + "eval_episodes = 1\n",
    )
    .unwrap();
    let run_dir = dir.join("run");
    let mut train = Train::spawn(&[
        config.to_str().unwrap(),
        "--run-dir",
        run_dir.to_str().unwrap(),
    ]);
    let learner = spawned_pid(&mut train, "learner");
    let evaluator = spawned_pid(&mut train, "evaluator");
    let mut before = Value::Null;
    for _ in 0..3 {
        before = train.until("update");
    }
    kill9(learner);
    // Rows the killed learner printed before it died may still be on their way.
    let mut restarted = false;
    let resumed = loop {
        let event = train
            .next()
            .expect("train exited before the learner resumed");
        match event["event"].as_str() {
            Some("update") => before = event,
            Some("restarted") => {
                assert_eq!(event["role"], "learner", "{event}");
                restarted = true;
            }
            Some("resumed") => break event,
            _ => {}
        }
    };
    assert!(restarted, "resumed without a restarted line");
    let done = row(&before)["update"].as_u64().unwrap();
    // The checkpoint is written before the version it holds is published, and the row
    // printed after: it holds the last printed update (or one more if the learner died
    // between the two).
    let from = resumed["update"].as_u64().unwrap();
    assert!(from == done || from == done + 1, "{resumed} after {before}");
    // Its weights go out again under the checkpoint's version (so the run numbers its
    // versions as it would have without the kill): the last published one, or the next.
    assert_eq!(
        resumed["version"].as_u64().unwrap(),
        row(&before)["published"].as_u64().unwrap() + (from - done),
        "{resumed} after {before}"
    );
    let next = train.until("update");
    assert_eq!(row(&next)["update"], from + 1, "{next}");
    assert!(row(&next)["frames"].as_u64() > row(&before)["frames"].as_u64());
    assert_eq!(row(&next)["policy_version"], resumed["version"], "{next}");
    let mut last = next;
    for _ in 0..2 {
        let update = train.until("update");
        assert!(row(&update)["frames"].as_u64() > row(&last)["frames"].as_u64());
        last = update;
    }
    // A killed evaluator is restarted and training goes on; the new one evaluates versions
    // newer than any the old one reported.
    let evaluated_before = row(&last)["test_policy_version"].as_u64().unwrap_or(0);
    kill9(evaluator);
    train.until_where("restarted", |v| v["role"] == "evaluator");
    let again = spawned_pid(&mut train, "evaluator");
    assert_ne!(again, evaluator);
    // Versions published from here on were never seen by the killed evaluator.
    let first_after = train.until("update");
    let killed_at = row(&first_after)["update"].as_u64().unwrap();
    let published_at = row(&first_after)["published"].as_u64().unwrap();
    loop {
        let update = train.until("update");
        let version = row(&update)["test_policy_version"].as_u64().unwrap_or(0);
        if version > evaluated_before && version > published_at {
            assert!(row(&update)["test_return"].as_f64().unwrap().is_finite());
            break;
        }
        assert!(
            row(&update)["update"].as_u64().unwrap() < killed_at + 200,
            "no new evaluation since the evaluator restarted: {update}"
        );
    }
    stop(train);
    let rows = check_rows(&run_dir);
    assert!(rows.len() as u64 >= from + 3, "{} rows", rows.len());
    assert!(run_dir.join("checkpoints/latest.safetensors").is_file());
    // The evaluator's reports reach the learner's rows.
    let evaluated: Vec<&Value> = rows
        .iter()
        .filter(|r| r.get("test_return").is_some())
        .collect();
    assert!(!evaluated.is_empty(), "no row has test_return");
    for r in evaluated {
        assert!(r["test_return"].as_f64().unwrap().is_finite(), "{r}");
        let success = r["test_success"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&success), "{r}");
    }

    // A checkpoint the learner's arguments do not fit, or no checkpoint at all, is bad
    // input (exit 2, before it connects anywhere); `--fresh` ignores it.
    let learner = |extra: &[&str]| {
        let mut args = vec!["learner", "--server", "grpc://127.0.0.1:1", "--task"];
        args.extend_from_slice(extra);
        args.extend(["--run-dir", run_dir.to_str().unwrap()]);
        std::process::Command::new(common::EXE)
            .args(&args)
            .output()
            .unwrap()
    };
    let other_seed = learner(&["Empty-5x5", "--seed", "9"]);
    assert_eq!(other_seed.status.code(), Some(2), "{other_seed:?}");
    let stderr = String::from_utf8_lossy(&other_seed.stderr);
    assert!(stderr.contains("--fresh"), "{stderr}");
    std::fs::write(
        run_dir.join("checkpoints/latest.safetensors"),
        b"not a checkpoint",
    )
    .unwrap();
    let corrupt = learner(&["Empty-5x5"]);
    assert_eq!(corrupt.status.code(), Some(2), "{corrupt:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_buffer_server_restarts_with_its_demos_and_the_run_goes_on() {
    let dir = scratch("server");
    let dataset = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/O1Dlhb_bot.safetensors");
    let config = write_config(&dir, "O1Dlhb", "");
    std::fs::write(
        &config,
        std::fs::read_to_string(&config).unwrap().replace(
            "[learner]\n",
            &format!(
                "[demos]\ndataset = {:?}\n[learner]\nconcurrent = true\nbc_batches = 1\nbc_batch_size = 32\n",
                dataset.display().to_string()
            ),
        ),
    )
    .unwrap();
    let run_dir = dir.join("run");
    let mut train = Train::spawn(&[
        config.to_str().unwrap(),
        "--run-dir",
        run_dir.to_str().unwrap(),
    ]);
    let server = train.until_where("spawned", |v| v["role"] == "buffer-server");
    let grpc = server["grpc"].as_str().unwrap().to_owned();
    let mut before = Value::Null;
    for _ in 0..2 {
        before = train.until("update");
    }
    let demos_before = status(&grpc);
    assert!(
        demos_before["demo_rows"].as_u64().unwrap() > 0,
        "{demos_before}"
    );
    let served_before_kill = row(&before)["published"].as_u64().unwrap();
    kill9(server["pid"].as_u64().unwrap() as u32);
    // The restarted server holds no weights. The learner serves them again in one of two
    // ways: it finds the server without its version and republishes it (`republished`),
    // or the kill fell while it was publishing its next version, which then went to the
    // new server (the next `update` rows). The restarted server's `spawned` line comes from
    // another process, in either order.
    let (mut respawned, mut served_again) = (None, None);
    while respawned.is_none() || served_again.is_none() {
        let event = train
            .next()
            .expect("train exited before the server came back");
        match event["event"].as_str() {
            Some("restarted") => assert_eq!(event["role"], "buffer-server", "{event}"),
            Some("spawned") if event["role"] == "buffer-server" => {
                assert_eq!(event["grpc"], grpc.as_str(), "same port");
                respawned = Some(event);
            }
            Some("republished") => served_again = event["version"].as_u64(),
            Some("update") => {
                if respawned.is_some() {
                    served_again = served_again.or(row(&event)["published"].as_u64());
                }
                before = event;
            }
            _ => {}
        }
    }
    // The demos table comes back from the data dir (the offline demos were durable before
    // SubmitDemos answered; online episodes go through the same write-ahead log). Ranking
    // may have replaced episodes since `demos_before`, so the sizes need not match, but a
    // table rebuilt from nothing would hold a few online episodes at most.
    let demos_after = status(&grpc);
    let rows = |s: &Value| s["demo_rows"].as_u64().unwrap();
    assert!(
        rows(&demos_after) > 0 && rows(&demos_after) >= rows(&demos_before) / 2,
        "{demos_after} after {demos_before}"
    );
    // Versions go on from what the old server served (the learner's version is published
    // again as it was); training continues, and the new server serves the learner's latest
    // version (checked below).
    let served_again = served_again.unwrap();
    assert!(
        served_again >= served_before_kill,
        "served {served_again} after the restart, {served_before_kill} before"
    );
    let mut last = before;
    for _ in 0..3 {
        let update = train.until("update");
        assert!(row(&update)["frames"].as_u64() > row(&last)["frames"].as_u64());
        assert!(row(&update)["published"].as_u64() > row(&last)["published"].as_u64());
        last = update;
    }
    let live = status(&grpc);
    assert!(
        live["version"].as_u64() >= row(&last)["published"].as_u64(),
        "{live}"
    );
    stop(train);
    check_rows(&run_dir);
    let _ = std::fs::remove_dir_all(&dir);
}
