//! `headstart bench train`: end-to-end training throughput, side by side in one invocation
//! with `benches/train_torch.py` (the paper's loop in PyTorch, 1 env):
//!
//! - the default job (`headstart train`, O1Dlhb, bundled bot demos, 3,000 BC pre-training
//!   steps, concurrent BC 5 x 256, 2 actors x 8 envs) for `--frames`, recording when
//!   return_mean100 first reaches `--target-return`;
//! - PPO only on MN12S10 (`configs/ppo-mn12s10.toml`) with each of `--actors` actor
//!   counts x `--envs` envs, for `--frames`;
//! - the PyTorch loop on the same two tasks for `--torch-frames` (it is ~20x slower).
//!
//! Each run is a real `headstart train` process tree (or a Python process) with its own run
//! folder under `--out`; curves of ours against torch go to `--out/curves-*.png`. Prints one
//! JSON object with every row and the ratios. fps is measured over the online phase (first
//! to last update row), so start-up and BC pre-training do not count; `e2e_fps` includes them.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use serde_json::{Value, json};

use super::bad_input;
use super::plot::{self, XAxis};

/// The PPO-only MN12S10 config (the paper's 1-env config; the bench overrides the actors).
const PPO_MN12S10: &str = include_str!("../../configs/ppo-mn12s10.toml");
/// The demos the default job and its torch counterpart load.
const DEFAULT_DEMOS: &str = "data/O1Dlhb_bot.safetensors";
/// Frames per PPO update in every run (Table A, MiniGrid).
const STEPS_PER_UPDATE: u64 = 2048;

#[derive(Args, Debug, Clone)]
pub struct TrainBenchArgs {
    /// Print JSON (the only output format; accepted for symmetry with the other benches).
    #[arg(long)]
    pub json: bool,
    /// Frames per run of ours.
    #[arg(long, default_value_t = 204_800)]
    pub frames: u64,
    /// Actor counts for the PPO-only MN12S10 runs (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub actors: Vec<usize>,
    /// Envs per actor in the MN12S10 runs.
    #[arg(long, default_value_t = 8)]
    pub envs: usize,
    /// BC pre-training steps of the default job (and of its torch counterpart).
    #[arg(long, default_value_t = 3000)]
    pub pretrain_steps: usize,
    /// return_mean100 whose first crossing is reported as time_to_target_s.
    #[arg(long, default_value_t = 0.8)]
    pub target_return: f64,
    /// Python with torch, minigrid and safetensors (`benches/learner_setup.sh`).
    #[arg(long, default_value = ".venv-bench/bin/python")]
    pub torch_python: PathBuf,
    /// The PyTorch loop.
    #[arg(long, default_value = "benches/train_torch.py")]
    pub torch_script: PathBuf,
    /// Frames per torch run.
    #[arg(long, default_value_t = 40_960)]
    pub torch_frames: u64,
    /// Run only our side.
    #[arg(long)]
    pub skip_torch: bool,
    /// Skip the default job (O1Dlhb) rows.
    #[arg(long)]
    pub skip_default: bool,
    /// Folder for the run folders and curves.
    #[arg(long, default_value = "runs/bench-train")]
    pub out: PathBuf,
    /// Run everything this many times, alternating ours and torch (`--out/round-K/` each);
    /// `summary` gives the medians over rounds, since one run of either side is noisy.
    #[arg(long, default_value_t = 1)]
    pub rounds: usize,
}

/// One measured run, as printed in `rows`.
struct RunRow {
    row: Value,
    run_dir: PathBuf,
}

pub fn bench(args: TrainBenchArgs) -> anyhow::Result<()> {
    check(&args)?;
    let load_before = load_average();
    let exe = std::env::current_exe().context("locating this executable")?;
    let mut rows = Vec::new();
    let mut ratios = Vec::new();
    let mut curves = Vec::new();
    for round in 0..args.rounds {
        let out = if args.rounds == 1 {
            args.out.clone()
        } else {
            args.out.join(format!("round-{round}"))
        };
        let round_args = TrainBenchArgs {
            out,
            ..args.clone()
        };
        let first_row = rows.len();
        let first_ratio = ratios.len();
        one_round(&exe, &round_args, &mut rows, &mut ratios, &mut curves)?;
        for item in rows[first_row..]
            .iter_mut()
            .chain(&mut ratios[first_ratio..])
        {
            item["round"] = round.into();
        }
    }

    let out = json!({
        "bench": "train",
        "load_average_before": load_before,
        "load_average_after": load_average(),
        "cores": std::thread::available_parallelism().map(|n| n.get()).ok(),
        // Inherited by every role; the learner's candle threads depend on it.
        "rayon_num_threads": std::env::var("RAYON_NUM_THREADS").ok(),
        "rounds": args.rounds,
        "rows": rows,
        "ratios": ratios,
        "summary": summarize(&ratios),
        "curves": curves,
    });
    println!("{out}");
    Ok(())
}

/// Per pair (in first-seen order): every round's fps of both sides, their medians, and the
/// ratio of the medians.
fn summarize(ratios: &[Value]) -> Value {
    let mut names: Vec<&str> = Vec::new();
    for r in ratios {
        let name = r["name"].as_str().unwrap_or_default();
        if !names.contains(&name) {
            names.push(name);
        }
    }
    let median = |mut xs: Vec<f64>| -> Option<f64> {
        xs.sort_by(f64::total_cmp);
        let n = xs.len();
        match n {
            0 => None,
            _ if n % 2 == 1 => Some(xs[n / 2]),
            _ => Some((xs[n / 2 - 1] + xs[n / 2]) / 2.0),
        }
    };
    let summary: Vec<Value> = names
        .into_iter()
        .map(|name| {
            let pick = |key: &str| -> Vec<f64> {
                ratios
                    .iter()
                    .filter(|r| r["name"] == name)
                    .filter_map(|r| r[key].as_f64())
                    .collect()
            };
            let (ours, torch) = (pick("fps"), pick("torch_fps"));
            let (ours_median, torch_median) = (median(ours.clone()), median(torch.clone()));
            let ratio = match (ours_median, torch_median) {
                (Some(a), Some(b)) if b > 0.0 => Some(a / b),
                _ => None,
            };
            json!({
                "name": name,
                "fps": ours,
                "torch_fps": torch,
                "fps_median": ours_median,
                "torch_fps_median": torch_median,
                "fps_ratio_of_medians": ratio,
            })
        })
        .collect();
    Value::Array(summary)
}

/// One round: the default job and its torch counterpart, then torch MN12S10 and ours with
/// each actor count.
fn one_round(
    exe: &Path,
    args: &TrainBenchArgs,
    rows: &mut Vec<Value>,
    ratios: &mut Vec<Value>,
    curves: &mut Vec<String>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    if !args.skip_default {
        let ours = run_ours(
            exe,
            args,
            "default-o1dlhb",
            None,
            &[
                format!("learner.total_frames={}", args.frames),
                format!("learner.pretrain_steps={}", args.pretrain_steps),
            ],
            json!({"task": "O1Dlhb", "mode": "default", "actors": 2, "envs": 8}),
        )?;
        let torch = (!args.skip_torch)
            .then(|| {
                let mut extra = vec![
                    "--demos".to_owned(),
                    DEFAULT_DEMOS.to_owned(),
                    "--pretrain-steps".to_owned(),
                    args.pretrain_steps.to_string(),
                ];
                extra.extend(["--target-return".into(), args.target_return.to_string()]);
                run_torch(args, "torch-o1dlhb", "O1Dlhb", "default", &extra)
            })
            .transpose()?;
        if let Some(torch) = &torch {
            rows.push(torch.row.clone());
        }
        finish_pair(
            args,
            "O1Dlhb default job",
            "o1dlhb",
            ours,
            torch.as_ref(),
            rows,
            ratios,
            curves,
        )?;
    }

    let config = args.out.join("ppo-mn12s10.toml");
    std::fs::write(&config, PPO_MN12S10)
        .with_context(|| format!("writing {}", config.display()))?;
    let torch_mn = (!args.skip_torch)
        .then(|| {
            run_torch(
                args,
                "torch-mn12s10-ppo",
                "MN12S10",
                "ppo",
                &["--ppo-only".into()],
            )
        })
        .transpose()?;
    if let Some(torch) = &torch_mn {
        rows.push(torch.row.clone());
    }
    let total = args.frames.div_ceil(STEPS_PER_UPDATE) * STEPS_PER_UPDATE;
    for &count in &args.actors {
        let ours = run_ours(
            exe,
            args,
            &format!("ppo-mn12s10-a{count}"),
            Some(&config),
            &[
                format!("learner.total_frames={total}"),
                format!("actors.count={count}"),
                format!("actors.envs={}", args.envs),
            ],
            json!({"task": "MN12S10", "mode": "ppo", "actors": count, "envs": args.envs}),
        )?;
        finish_pair(
            args,
            &format!("MN12S10 PPO only, {count} actor(s) x {} envs", args.envs),
            &format!("mn12s10-a{count}"),
            ours,
            torch_mn.as_ref(),
            rows,
            ratios,
            curves,
        )?;
    }

    Ok(())
}

fn check(args: &TrainBenchArgs) -> anyhow::Result<()> {
    if args.frames == 0 || args.torch_frames == 0 {
        return Err(bad_input("--frames and --torch-frames must be at least 1"));
    }
    if args.rounds == 0 {
        return Err(bad_input("--rounds must be at least 1"));
    }
    if args.actors.is_empty() || args.actors.contains(&0) {
        return Err(bad_input("--actors: give actor counts of at least 1"));
    }
    if args.envs == 0 {
        return Err(bad_input("--envs must be at least 1"));
    }
    for &count in &args.actors {
        if !2048usize.is_multiple_of(count * args.envs) {
            return Err(bad_input(format!(
                "--actors {count} x --envs {}: must divide the 2048 steps of an update",
                args.envs
            )));
        }
    }
    if !args.target_return.is_finite() {
        return Err(bad_input("--target-return must be finite"));
    }
    if !args.skip_default && !Path::new(DEFAULT_DEMOS).is_file() {
        return Err(bad_input(format!(
            "{DEFAULT_DEMOS}: not found (run from the repository root, or pass --skip-default)"
        )));
    }
    if !args.skip_torch {
        if !args.torch_python.is_file() {
            return Err(bad_input(format!(
                "--torch-python {}: not found (benches/learner_setup.sh creates it; or --skip-torch)",
                args.torch_python.display()
            )));
        }
        if !args.torch_script.is_file() {
            return Err(bad_input(format!(
                "--torch-script {}: not found (run from the repository root)",
                args.torch_script.display()
            )));
        }
    }
    Ok(())
}

/// `headstart train [config] overrides --target-return <never>` in its own run folder.
fn run_ours(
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
    eprintln!("[bench train] {name}: {command:?}");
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
fn run_torch(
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
fn finish_pair(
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

fn ratio(name: &str, ours: &Value, torch: &Value) -> Value {
    let ratio = match (ours.as_f64(), torch.as_f64()) {
        (Some(a), Some(b)) if b > 0.0 => Some(a / b),
        _ => None,
    };
    json!({"name": name, "fps": ours, "torch_fps": torch, "fps_ratio": ratio})
}

/// (frames, wall_s, return_mean100) of every metrics row.
fn read_series(path: &Path) -> anyhow::Result<Vec<(f64, f64, Option<f64>)>> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut out = Vec::new();
    for line in std::io::BufReader::new(file).lines() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let row: Value =
            serde_json::from_str(&line).with_context(|| format!("parsing {}", path.display()))?;
        if let (Some(frames), Some(wall)) = (row["frames"].as_f64(), row["wall_s"].as_f64()) {
            out.push((frames, wall, row["return_mean100"].as_f64()));
        }
    }
    if out.is_empty() {
        anyhow::bail!("{}: no update rows", path.display());
    }
    Ok(out)
}

/// Throughput and sample efficiency of one run from its metrics rows.
fn measure(series: &[(f64, f64, Option<f64>)], target: f64) -> Value {
    let first = series[0];
    let last = series[series.len() - 1];
    // Online fps: frames after the first update over the time after it, so that process
    // start-up, demo submission and BC pre-training are not counted.
    let fps =
        (series.len() > 1 && last.1 > first.1).then(|| (last.0 - first.0) / (last.1 - first.1));
    let reached = series
        .iter()
        .find(|(_, _, r)| r.is_some_and(|r| r >= target));
    json!({
        "frames": last.0,
        "updates": series.len(),
        "wall_s": last.1,
        "fps": fps,
        "e2e_fps": last.0 / last.1.max(1e-9),
        "return_mean100": last.2,
        "target_return": target,
        "time_to_target_s": reached.map(|p| p.1),
        "frames_to_target": reached.map(|p| p.0),
    })
}

fn merge(into: &mut Value, from: Value) {
    if let (Value::Object(into), Value::Object(from)) = (into, from) {
        into.extend(from);
    }
}

/// The last stdout line that is a JSON object with `key == value`.
fn last_json_line(stdout: &[u8], key: &str, value: &str) -> Option<Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .rev()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .find(|v| v[key] == value)
}

/// The 1, 5 and 15 minute load averages (Linux), to print next to the numbers.
fn load_average() -> Value {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|text| {
            text.split_whitespace()
                .take(3)
                .filter_map(|v| v.parse::<f64>().ok())
                .collect::<Vec<_>>()
        })
        .map_or(Value::Null, |v| json!(v))
}
