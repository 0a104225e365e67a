//! `headstart eval` on real runs, and the BC-only `pretrain_eval` row: a short `train
//! --serial` run's checkpoint evaluated over a level range (every level visited, the same
//! output for the same seed, bad input exits 2), a serial run that pre-trains (the row
//! first, kept across `--resume`), and a short service run of the default job that
//! pre-trains from the bundled bot demos (the learner's row, the run folder's config as the
//! defaults of `eval`). No timing thresholds.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{EXE, Train, read_rows};
use serde_json::Value;

fn headstart(args: &[&str]) -> Output {
    Command::new(EXE).args(args).output().unwrap()
}

/// `headstart eval ARGS --json`, which must succeed: its one JSON object and its stdout.
fn eval_json(args: &[&str]) -> (Value, String) {
    let out = headstart(&[&["eval"][..], args, &["--json"]].concat());
    assert!(out.status.success(), "eval {args:?}: {out:?}");
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "one JSON object expected: {stdout}");
    (serde_json::from_str(lines[0]).unwrap(), stdout)
}

/// A bad `headstart eval ARGS`: exit code 2 and its stderr.
fn eval_refused(args: &[&str]) -> String {
    let out = headstart(&[&["eval"][..], args].concat());
    assert_eq!(out.status.code(), Some(2), "eval {args:?}: {out:?}");
    String::from_utf8(out.stderr).unwrap()
}

fn serial(args: &[&str]) {
    let out = headstart(&[&["train", "--serial"][..], args].concat());
    assert!(out.status.success(), "train --serial {args:?}: {out:?}");
}

fn in_unit(row: &Value, key: &str) -> f64 {
    let value = row[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no {key} in {row}"));
    assert!((0.0..=1.0).contains(&value), "{key} in {row}");
    value
}

#[test]
fn eval_of_a_serial_checkpoint_covers_the_levels_and_repeats() {
    let dir = common::scratch("serial");
    let run = dir.join("run");
    let run_dir = run.to_str().unwrap();
    serial(&[
        "--task",
        "Empty-5x5",
        "--envs",
        "4",
        "--steps-per-update",
        "256",
        "--max-frames",
        "1024",
        "--run-dir",
        run_dir,
    ]);
    // 14 episodes over 6 levels: i mod 6, so levels 10 and 11 get 3, the others 2.
    let args = [
        run_dir,
        "--task",
        "Empty-5x5",
        "--levels",
        "10..16",
        "--episodes",
        "14",
        "--seed",
        "3",
    ];
    let (report, stdout) = eval_json(&args);
    assert_eq!(report["task"], "Empty-5x5", "{report}");
    assert_eq!(report["levels"], serde_json::json!([10, 16]));
    assert_eq!(report["episodes"], 14);
    assert_eq!(report["greedy"], false);
    assert_eq!(report["policy_version"], 4, "four updates of 256 frames");
    assert!(
        report["source"]
            .as_str()
            .unwrap()
            .ends_with("checkpoints/latest.safetensors")
    );
    let per_level = report["per_level"].as_array().unwrap();
    let levels: Vec<u64> = per_level
        .iter()
        .map(|l| l["level"].as_u64().unwrap())
        .collect();
    assert_eq!(levels, [10, 11, 12, 13, 14, 15]);
    let counts: Vec<u64> = per_level
        .iter()
        .map(|l| l["episodes"].as_u64().unwrap())
        .collect();
    assert_eq!(counts, [3, 3, 2, 2, 2, 2]);
    for entry in per_level {
        in_unit(entry, "mean_return");
        in_unit(entry, "success_rate");
    }
    in_unit(&report, "mean_return");
    in_unit(&report, "success_rate");
    assert!(report["std_return"].as_f64().unwrap() >= 0.0);
    let length = report["mean_length"].as_f64().unwrap();
    assert!((1.0..=100.0).contains(&length), "{report}");
    // The same seed gives the same output, byte for byte; the checkpoint file itself too.
    assert_eq!(eval_json(&args).1, stdout);
    let file = run.join("checkpoints").join("latest.safetensors");
    let mut by_file = args;
    by_file[0] = file.to_str().unwrap();
    let (same, _) = eval_json(&by_file);
    assert_eq!(same["per_level"], report["per_level"]);
    // Greedy actions: each level's episodes are the same episode.
    let mut greedy_args = args.to_vec();
    greedy_args.push("--greedy");
    let (greedy, _) = eval_json(&greedy_args);
    assert_eq!(greedy["greedy"], true);
    for entry in greedy["per_level"].as_array().unwrap() {
        let success = entry["success_rate"].as_f64().unwrap();
        assert!(success == 0.0 || success == 1.0, "{entry}");
    }
    // The summary for people.
    let out = headstart(&[&["eval"][..], &args].concat());
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("success rate") && text.contains("Empty-5x5"),
        "{text}"
    );

    // Bad input names what and where, with exit code 2.
    let missing = dir.join("nowhere");
    let stderr = eval_refused(&[
        missing.to_str().unwrap(),
        "--task",
        "Empty-5x5",
        "--levels",
        "0..4",
    ]);
    assert!(stderr.contains("nowhere"), "{stderr}");
    let stderr = eval_refused(&[run_dir, "--task", "Empty-5x5", "--levels", "5..5"]);
    assert!(
        stderr.contains("--levels") && stderr.contains("5..5"),
        "{stderr}"
    );
    let metrics = run.join("metrics.jsonl");
    let stderr = eval_refused(&[
        metrics.to_str().unwrap(),
        "--task",
        "Empty-5x5",
        "--levels",
        "0..4",
    ]);
    assert!(stderr.contains("neither a checkpoint"), "{stderr}");
    // A serial run has no config.toml: the task and the levels must be given.
    let stderr = eval_refused(&[run_dir, "--levels", "0..4"]);
    assert!(stderr.contains("--task"), "{stderr}");
    let stderr = eval_refused(&[run_dir, "--task", "NoSuchTask", "--levels", "0..4"]);
    assert!(stderr.contains("NoSuchTask"), "{stderr}");
    let stderr = eval_refused(&[
        dir.to_str().unwrap(),
        "--task",
        "Empty-5x5",
        "--levels",
        "0..4",
    ]);
    assert!(
        stderr.contains("checkpoints/latest.safetensors"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn dataset() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/O1Dlhb_bot.safetensors")
        .display()
        .to_string()
}

#[test]
fn a_serial_run_that_pretrains_writes_the_bc_only_row_first_and_keeps_it_on_resume() {
    let dir = common::scratch("serial-pretrain");
    let run = dir.join("run");
    let demos = dataset();
    let base = [
        "--task",
        "O1Dlhb",
        "--envs",
        "4",
        "--steps-per-update",
        "256",
        "--demos",
        demos.as_str(),
        "--pretrain-steps",
        "20",
        "--pretrain-eval-episodes",
        "8",
        "--test-levels",
        "20000..20004",
        "--run-dir",
        run.to_str().unwrap(),
    ];
    serial(&[&base[..], &["--max-frames", "256"]].concat());
    let rows = read_rows(&run.join("metrics.jsonl"));
    assert_eq!(rows.len(), 2, "{rows:?}");
    let row = &rows[0];
    assert_eq!(row["event"], "pretrain_eval", "{row}");
    assert_eq!(row["update"], 0, "{row}");
    assert_eq!(row["pretrain_steps"], 20, "{row}");
    assert_eq!(row["pretrain_eval_episodes"], 8, "{row}");
    assert_eq!(row["pretrain_eval_levels"], serde_json::json!([0, 10000]));
    assert_eq!(
        row["pretrain_eval_test_levels"],
        serde_json::json!([20000, 20004])
    );
    for key in [
        "pretrain_eval_return",
        "pretrain_eval_success",
        "pretrain_eval_test_return",
        "pretrain_eval_test_success",
    ] {
        in_unit(row, key);
    }
    assert_eq!(rows[1]["event"], "update");
    assert_eq!(rows[1]["update"], 1);
    // The resumed run drops rows past its checkpoint by `update`; the BC-only row stays.
    serial(&[&base[..], &["--max-frames", "512", "--resume"]].concat());
    let resumed = read_rows(&run.join("metrics.jsonl"));
    assert_eq!(resumed.len(), 3, "{resumed:?}");
    assert_eq!(resumed[0], rows[0]);
    assert_eq!(resumed[2]["update"], 2);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The default job (O1Dlhb from the bundled bot demos) with 200 pre-training steps and two
/// updates: the learner evaluates the pre-trained policy on the training and test levels and
/// writes the `pretrain_eval` row before the first update's; `headstart plot` and `eval` of
/// the run folder still work (the resolved config.toml gives eval's defaults).
#[test]
fn a_service_run_that_pretrains_writes_the_bc_only_row() {
    let dir = common::scratch("service");
    let run = dir.join("run");
    let run_dir = run.to_str().unwrap();
    let mut train = Train::spawn(&[
        "learner.pretrain_steps=200",
        "learner.total_frames=4096",
        "learner.pretrain_eval_episodes=20",
        "env.test_levels={start=100000,count=10}",
        "--run-dir",
        run_dir,
    ]);
    let printed = train.until("pretrain_eval");
    assert_eq!(printed["pretrain_eval_episodes"], 20, "{printed}");
    let stopped = train.until("stopped");
    assert_eq!(stopped["reason"], "total_frames", "{stopped}");
    assert!(train.child.wait().unwrap().success());

    let rows = read_rows(&run.join("metrics.jsonl"));
    assert_eq!(rows.len(), 3, "{rows:?}");
    let row = &rows[0];
    assert_eq!(row["event"], "pretrain_eval", "{row}");
    assert_eq!(row["update"], 0, "{row}");
    assert_eq!(row["policy_version"], 0, "{row}");
    assert_eq!(row["pretrain_steps"], 200, "{row}");
    assert_eq!(row["pretrain_eval_levels"], serde_json::json!([0, 10000]));
    assert_eq!(
        row["pretrain_eval_test_levels"],
        serde_json::json!([100000, 100010])
    );
    for key in [
        "pretrain_eval_return",
        "pretrain_eval_success",
        "pretrain_eval_test_return",
        "pretrain_eval_test_success",
    ] {
        in_unit(row, key);
    }
    assert!(row.get("return_mean100").is_none() && row.get("wall_s").is_none());
    for (i, update) in rows[1..].iter().enumerate() {
        assert_eq!(update["update"], i as u64 + 1, "{update}");
    }
    // The curve's points are the update rows with a return (null until a full window);
    // the BC-only row is none of them.
    let out = headstart(&["plot", run_dir]);
    assert!(out.status.success(), "{out:?}");
    let plotted: Value = serde_json::from_slice(&out.stdout).unwrap();
    let with_return = rows.iter().filter(|r| r["return_mean100"].is_f64()).count();
    assert_eq!(plotted["points"], with_return as u64, "{plotted}");

    // eval takes the task and the levels from the run's config.toml.
    let (report, _) = eval_json(&[run_dir, "--episodes", "4"]);
    assert_eq!(report["task"], "O1Dlhb", "{report}");
    assert_eq!(report["levels"], serde_json::json!([0, 10000]));
    assert_eq!(report["policy_version"], 2, "{report}");
    let (test, _) = eval_json(&[run_dir, "--episodes", "12", "--levels", "test"]);
    assert_eq!(test["levels"], serde_json::json!([100000, 100010]));
    let per_level = test["per_level"].as_array().unwrap();
    assert_eq!(per_level.len(), 10, "{test}");
    let played: u64 = per_level
        .iter()
        .map(|l| l["episodes"].as_u64().unwrap())
        .sum();
    assert_eq!(played, 12);
    // The checkpoint file inside the run folder finds the same config.
    let file = run.join("checkpoints/latest.safetensors");
    let (same, _) = eval_json(&[file.to_str().unwrap(), "--episodes", "4"]);
    assert_eq!(same["per_level"], report["per_level"]);
    let _ = std::fs::remove_dir_all(&dir);
}
