//! The measured runs: `headstart train` and the PyTorch loop, each a process with its own
//! run folder and stderr log, and a pair's rows, fps ratio and charts.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::Context;
use serde_json::{Value, json};

use super::TrainBenchArgs;
use super::stats::{measure, merge, ratio, read_series};
use crate::cmd::plot::{self, XAxis};
use crate::cmd::progress;

/// One measured run, as printed in `rows`.
pub(super) struct RunRow {
    pub(super) row: Value,
    run_dir: PathBuf,
}

/// `headstart train [config] overrides --target-return <never>` in its own run folder.
pub(super) fn run_ours(
    exe: &Path,
    args: &TrainBenchArgs,
    name: &str,
    config: Option<&Path>,
    overrides: &[String],
    labels: Value,
) -> anyhow::Result<RunRow> {
    let run_dir = args.out.join(name);
    let mut command = Command::new(exe);
    command.arg("train");
    if let Some(config) = config {
        command.arg(config);
    }
    // A target above any return: the run goes on to total_frames; the crossing of
    // --target-return is read from metrics.jsonl.
    command
        .args(overrides)
        .args(["--target-return", "1e9", "--run-dir"])
        .arg(&run_dir);
    let (output, command_s) = run_logged(command, args, name, "`headstart train`")?;
    let stopped = last_json_line(&output.stdout, "event", "stopped")
        .with_context(|| format!("{name}: `headstart train` printed no `stopped` line"))?;
    let series = read_series(&run_dir.join("metrics.jsonl"))?;
    let mut row = measure(&series, args.target_return);
    merge(&mut row, labels);
    merge(
        &mut row,
        json!({
            "impl": "headstart",
            "command_s": command_s,
            "stopped": stopped["reason"],
            "run_dir": run_dir.display().to_string(),
        }),
    );
    Ok(RunRow { row, run_dir })
}

/// Runs one benchmark process to completion, its stderr in `--out/<name>.stderr.log`;
/// returns its output and wall time in seconds, or an error naming `what` and the log.
fn run_logged(
    mut command: Command,
    args: &TrainBenchArgs,
    name: &str,
    what: &str,
) -> anyhow::Result<(std::process::Output, f64)> {
    progress::say(format!("[bench train] {name}: {command:?}"));
    let log = args.out.join(format!("{name}.stderr.log"));
    let stderr_log =
        std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let started = Instant::now();
    let output = command
        .stdin(Stdio::null())
        .stderr(stderr_log)
        .output()
        .with_context(|| format!("running {:?}", command.get_program()))?;
    let command_s = started.elapsed().as_secs_f64();
    progress::advance(format!("{name} took {command_s:.0} s"));
    if !output.status.success() {
        anyhow::bail!(
            "{name}: {what} failed ({}); see {}",
            output.status,
            log.display()
        );
    }
    Ok((output, command_s))
}

/// `python benches/train_torch.py --task T --frames N ...`, torch on one thread.
pub(super) fn run_torch(
    args: &TrainBenchArgs,
    name: &str,
    task: &str,
    mode: &str,
    extra: &[String],
) -> anyhow::Result<RunRow> {
    let run_dir = args.out.join(name);
    let mut command = Command::new(&args.torch_python);
    command
        .arg(&args.torch_script)
        .args(["--task", task, "--frames"])
        .arg(args.torch_frames.to_string())
        .args(["--threads", "1", "--run-dir"])
        .arg(&run_dir)
        .args(extra)
        .env("OMP_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1");
    let what = args.torch_script.display().to_string();
    let (output, command_s) = run_logged(command, args, name, &what)?;
    let summary = last_json_line(&output.stdout, "bench", "train")
        .with_context(|| format!("{name}: the torch loop printed no summary line"))?;
    let series = read_series(&run_dir.join("metrics.jsonl"))?;
    let mut row = measure(&series, args.target_return);
    merge(
        &mut row,
        json!({
            "impl": "torch",
            "framework": summary["framework"],
            "task": task,
            "mode": mode,
            "actors": 1,
            "envs": 1,
            "command_s": command_s,
            "phase_s": summary["phase_s"],
            "run_dir": run_dir.display().to_string(),
        }),
    );
    Ok(RunRow { row, run_dir })
}

/// Appends our row and the fps ratio against `torch` (whose row is already listed), and
/// draws the pair's return-vs-frames and return-vs-wall-clock charts.
#[allow(clippy::too_many_arguments)]
pub(super) fn finish_pair(
    args: &TrainBenchArgs,
    name: &str,
    file_stem: &str,
    ours: RunRow,
    torch: Option<&RunRow>,
    rows: &mut Vec<Value>,
    ratios: &mut Vec<Value>,
    curves: &mut Vec<String>,
) -> anyhow::Result<()> {
    let mut series = vec![plot::Series::read(&ours.run_dir, "headstart")?];
    ratios.push(ratio(
        name,
        &ours.row["fps"],
        torch.map_or(&Value::Null, |t| &t.row["fps"]),
    ));
    rows.push(ours.row);
    if let Some(torch) = torch {
        series.push(plot::Series::read(&torch.run_dir, "torch loop (1 env)")?);
    }
    for axis in [XAxis::Frames, XAxis::Wall] {
        let path = args
            .out
            .join(format!("curves-{file_stem}-{}.png", axis.name()));
        plot::write_chart(&series, axis, name, &path)?;
        curves.push(path.display().to_string());
    }
    Ok(())
}

/// The last stdout line that is a JSON object with `key == value`.
fn last_json_line(stdout: &[u8], key: &str, value: &str) -> Option<Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .rev()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .find(|v| v[key] == value)
}
