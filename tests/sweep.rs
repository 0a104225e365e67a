//! `headstart sweep`: a smoke sweep (2 of the paper's configs x 2 seeds, cut to 65,536 frames)
//! killed after its first finished run and started again: the finished run is skipped, the
//! others finish, an interrupted run gives the same weights as the same run left alone, and
//! `headstart plot --sweep` draws the paper's figure and prints the seeds' numbers.

mod common;

use std::path::Path;
use std::process::Command;

use common::{EXE, Train, read_rows, scratch};
use serde_json::Value;

const CONFIGS: [&str; 2] = [
    "configs/ppo-o1dlhb.toml",
    "configs/concurrent-o1dlhb-90.toml",
];
const FRAMES: &str = "learner.total_frames=65536";

fn sweep(out: &Path, seeds: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["sweep"];
    args.extend(CONFIGS);
    args.extend([FRAMES, "--seeds", seeds, "--out", out.to_str().unwrap()]);
    args.extend(extra);
    Command::new(EXE).args(&args).output().unwrap()
}

fn events(output: &std::process::Output, event: &str) -> Vec<Value> {
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v["event"] == event)
        .collect()
}

fn weights_column(run: &Path) -> Vec<Value> {
    read_rows(&run.join("metrics.jsonl"))
        .into_iter()
        .filter(|r| r.get("update").is_some())
        .map(|r| r["weights_sha256"].clone())
        .collect()
}

#[test]
fn a_killed_sweep_resumes_where_it_stopped_with_the_same_results() {
    let dir = scratch("resume");
    let out = dir.join("sweep");
    let out_arg = out.to_str().unwrap();

    // Nothing done yet: the dry run lists 4 runs to do and runs none.
    let plan = sweep(&out, "0,1", &["--dry-run"]);
    assert!(plan.status.success(), "{plan:?}");
    let planned = events(&plan, "sweep_plan");
    assert_eq!(planned[0]["runs_to_do"], 4, "{planned:?}");
    assert!(!out.exists(), "a dry run created {}", out.display());

    // Kill the sweep (SIGKILL) once its first run has finished; its runs die with it.
    let mut args = vec![];
    args.extend(CONFIGS);
    args.extend([FRAMES, "--seeds", "0,1", "--jobs", "1", "--out", out_arg]);
    let mut first = Train::spawn_command("sweep", &args);
    let done = first.until("run_done");
    let first_run = done["run"].as_str().unwrap().to_owned();
    first.child.kill().unwrap();
    first.child.wait().unwrap();
    let unfinished = out.join("ppo-o1dlhb").join("s1");
    // The next run had started (or not): either way it has no marker.
    assert!(!unfinished.join("sweep-run.json").exists());

    let archive = dir.join("archive");
    let archive_arg = archive.to_str().unwrap();
    let resumed = sweep(&out, "0,1", &["--jobs", "2", "--archive", archive_arg]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let skipped: Vec<String> = events(&resumed, "run_skipped")
        .iter()
        .map(|v| v["run"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(skipped, vec![first_run], "only the finished run is skipped");
    assert_eq!(events(&resumed, "run_done").len(), 3);
    for config in ["ppo-o1dlhb", "concurrent-o1dlhb-90"] {
        for seed in ["s0", "s1"] {
            let marker: Value = serde_json::from_str(
                &std::fs::read_to_string(out.join(config).join(seed).join("sweep-run.json"))
                    .unwrap(),
            )
            .unwrap();
            assert_eq!(marker["status"], "done", "{config} {seed}");
            assert_eq!(marker["frames"], 65536, "{config} {seed}");
        }
    }

    // Same run alone, never interrupted: the same weights after every update.
    let alone = dir.join("alone");
    let output = Command::new(EXE)
        .args([
            "sweep",
            CONFIGS[0],
            FRAMES,
            "--seeds",
            "1",
            "--out",
            alone.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(output.status.success(), "{output:?}");
    let resumed_weights = weights_column(&unfinished);
    assert_eq!(resumed_weights.len(), 32);
    assert_eq!(
        resumed_weights,
        weights_column(&alone.join("ppo-o1dlhb").join("s1"))
    );

    // Everything done: a second resume runs nothing, and neither does a sweep into a new
    // folder that finds the runs in the archive (a fresh clone with the committed archive).
    let again = sweep(&out, "0,1", &["--dry-run"]);
    assert_eq!(events(&again, "sweep_plan")[0]["runs_to_do"], 0);
    let fresh = sweep(
        &dir.join("fresh"),
        "0,1",
        &["--dry-run", "--archive", archive_arg],
    );
    assert_eq!(
        events(&fresh, "sweep_plan")[0]["runs_to_do"],
        0,
        "{fresh:?}"
    );

    // A config whose resolved plan changed is refused, not overwritten.
    let changed = Command::new(EXE)
        .args(["sweep", CONFIGS[0], "learner.total_frames=32768"])
        .args(["--seeds", "0", "--out", out_arg])
        .output()
        .unwrap();
    assert_eq!(changed.status.code(), Some(2), "{changed:?}");
    assert!(
        String::from_utf8_lossy(&changed.stderr).contains("different config"),
        "{}",
        String::from_utf8_lossy(&changed.stderr)
    );

    // The paper's figure for these configs, and the numbers behind it.
    let figures = dir.join("figures");
    let plot = Command::new(EXE)
        .args([
            "plot",
            "--sweep",
            out_arg,
            "--out-dir",
            figures.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(plot.status.success(), "{plot:?}");
    let png = figures.join("concurrent-o1dlhb.png");
    assert!(
        std::fs::metadata(&png).unwrap().len() > 1000,
        "{}",
        png.display()
    );
    let summary = Command::new(EXE)
        .args(["plot", "--sweep", out_arg, "--summary"])
        .output()
        .unwrap();
    let lines: Vec<Value> = String::from_utf8_lossy(&summary.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2, "{lines:?}");
    for line in &lines {
        assert_eq!(line["seeds"], serde_json::json!([0, 1]), "{line}");
    }
    // The archive alone (gzipped curves) gives the same numbers.
    let archived = Command::new(EXE)
        .args(["plot", "--sweep", archive_arg, "--summary"])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&archived.stdout),
        String::from_utf8_lossy(&summary.stdout)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
