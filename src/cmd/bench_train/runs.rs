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
/// `labels` go into the row; their `target_return` (a number or null) is the return whose
/// first crossing the row reports.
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
    let mut row = measure(&series, labels["target_return"].as_f64());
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

/// One run of a PyTorch loop: `python SCRIPT ARGV --threads N --run-dir RUN_DIR`.
pub(super) struct TorchJob<'a> {
    /// The run folder's name under `--out`.
    pub(super) name: &'a str,
    pub(super) script: &'a Path,
    /// The script's own arguments (task, frames, ...).
    pub(super) argv: Vec<String>,
    /// torch's threads (and OMP's and MKL's).
    pub(super) threads: usize,
    /// Merged into the row (task, mode, actors, envs).
    pub(super) labels: Value,
}

/// Runs `job` with `--torch-python`; its row from the run's metrics.jsonl and summary line.
pub(super) fn run_torch(args: &TrainBenchArgs, job: TorchJob) -> anyhow::Result<RunRow> {
    let run_dir = args.out.join(job.name);
    let threads = job.threads.to_string();
    let mut command = Command::new(&args.torch_python);
    command
        .arg(job.script)
        .args(&job.argv)
        .args(["--threads", &threads, "--run-dir"])
        .arg(&run_dir)
        .env("OMP_NUM_THREADS", &threads)
        .env("MKL_NUM_THREADS", &threads);
    let what = job.script.display().to_string();
    let (output, command_s) = run_logged(command, args, job.name, &what)?;
    let summary = last_json_line(&output.stdout, "bench", "train")
        .with_context(|| format!("{}: the torch loop printed no summary line", job.name))?;
    let series = read_series(&run_dir.join("metrics.jsonl"))?;
    let target = job.labels["target_return"].as_f64();
    let mut row = measure(&series, target);
    merge(&mut row, job.labels);
    merge(
        &mut row,
        json!({
            "impl": "torch",
            "framework": summary["framework"],
            "threads": job.threads,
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
    torch_legend: &str,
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
        series.push(plot::Series::read(&torch.run_dir, torch_legend)?);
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
