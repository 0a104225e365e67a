//! `headstart sweep CONFIG... [section.key=value ...] --seeds 0,1,2 --out DIR [--jobs N]`:
//! every config x seed as one `headstart train` run (the service: the only mode that takes
//! a run config, and bit-identical to `--serial` in sync mode), `--jobs` at a time.
//!
//! Each run lives in `DIR/<config name>/s<seed>/` (the train run dir: `metrics.jsonl`,
//! `summary.json`, `curve.png`, `logs/`), with the child's stdout in `train.jsonl`, its stderr
//! in `train.log`, and `sweep-run.json` written only once the run finished as planned. That
//! marker is what makes the sweep resumable: a finished run (same resolved config, hash in
//! the marker) is skipped, an unfinished one (killed sweep, machine lost) starts again from
//! scratch in a clean folder, which gives the same result because a sync run is
//! deterministic. A failed run is retried once, then reported; the sweep goes on with the
//! rest and exits non-zero at the end.
//!
//! `--archive DIR` keeps what a figure needs of every finished run, small enough to commit:
//! `DIR/<config name>/s<seed>/` with the marker, `config.toml` and `curve.jsonl.gz` (every
//! metrics row's frames, returns, window counts, test return and wall time, and the BC-only
//! row; 20-60 KB per 10M-frame run). A run archived there counts as finished, so a sweep
//! on a fresh clone resumes from the committed archive (`docs/reproduction/runs`).
//!
//! Stdout: one JSON line per run (`run_done`, `run_failed`, `run_skipped`) and a last `sweep`
//! line. Stderr: one progress line per finished run with an ETA, or a bar on a terminal.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use serde_json::{Value, json};
use sha2::Digest;

use super::bad_input;
use super::train::TransportArg;
use super::train_service::resolve;

/// Frames per second one sweep job sustains on the 2-core development machine with
/// `--jobs 2` (MiniGrid, 1 actor x 1 env, sync; docs/BENCHMARKS.md, "sweep"): the estimate
/// before the sweep has timed any run of its own.
const DEFAULT_FPS_PER_JOB: f64 = 25_000.0;

/// How many runs a sweep starts at once unless `--jobs` says: measured on the 2-core
/// development machine (docs/BENCHMARKS.md, "sweep"), two 1-env sync runs side by side
/// finish in less wall time than one after the other; a third only slows the other two.
const DEFAULT_JOBS: usize = 2;

/// Name of the marker a finished run leaves in its folder.
const MARKER: &str = "sweep-run.json";

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Run configs (`configs/*.toml`) and `section.key=value` overrides for every one of
    /// them (for example `learner.total_frames=200000` for a smoke sweep).
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Seeds, comma-separated: each sets `learner.seed` and `actors.seed`.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    pub seeds: Vec<u64>,
    /// The sweep folder: one run folder per config and seed.
    #[arg(long)]
    pub out: PathBuf,
    /// Runs at once (default: 2, what this 2-core machine sustains; docs/BENCHMARKS.md).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// List the runs (done, to do, failed before) and the estimated wall time; run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Also keep each finished run's marker, config and a gzipped curve here, and count runs
    /// found here as finished (`docs/reproduction/runs`).
    #[arg(long)]
    pub archive: Option<PathBuf>,
    /// The actors' uplink (as `train --transport`).
    #[arg(long, value_enum, default_value = "shm")]
    pub transport: TransportArg,
}

/// One config x seed.
struct Planned {
    config_path: String,
    name: String,
    seed: u64,
    frames: u64,
    /// Inputs for `headstart train` (config path, overrides, seeds).
    inputs: Vec<String>,
    /// sha256 of the resolved config: a finished run counts only for the same plan.
    plan_sha256: String,
    dir: PathBuf,
    /// `--archive`'s folder for this run.
    archived: Option<PathBuf>,
}

impl Planned {
    fn label(&self) -> String {
        format!("{} s{}", self.name, self.seed)
    }
}

/// What a run folder holds at the start of a sweep.
enum Found {
    Done(Value),
    FailedBefore,
    ToDo,
}

pub fn run(args: SweepArgs) -> anyhow::Result<()> {
    let jobs = args.jobs.unwrap_or(DEFAULT_JOBS);
    if jobs == 0 {
        return Err(bad_input("--jobs must be at least 1"));
    }
    let plan = plan(&args)?;
    let mut todo = VecDeque::new();
    let mut done_fps = Vec::new();
    for run in plan {
        match found(&run)? {
            Found::Done(marker) => {
                if let (Some(frames), Some(wall)) =
                    (marker["frames"].as_f64(), marker["wall_s"].as_f64())
                {
                    done_fps.push(frames / wall.max(1e-9));
                }
                if !args.dry_run {
                    // Finished before --archive was given: archive it now.
                    if let Some(archived) = &run.archived
                        && !archived.join(MARKER).exists()
                        && run.dir.join(MARKER).exists()
                    {
                        archive(&run.dir, archived)?;
                    }
                    print_json(
                        &json!({"event": "run_skipped", "run": run.label(), "dir": run.dir, "reason": "finished before"}),
                    );
                }
                if args.dry_run {
                    eprintln!("done    {:<48} {}", run.label(), run.dir.display());
                }
            }
            state => {
                if args.dry_run {
                    let word = match state {
                        Found::FailedBefore => "failed",
                        _ => "to do",
                    };
                    eprintln!(
                        "{word:<7} {:<48} {:>6.1}M frames  {}",
                        run.label(),
                        run.frames as f64 / 1e6,
                        run.dir.display()
                    );
                }
                todo.push_back(run);
            }
        }
    }
    let fps_per_job = if done_fps.is_empty() {
        DEFAULT_FPS_PER_JOB
    } else {
        done_fps.iter().sum::<f64>() / done_fps.len() as f64
    };
    let todo_frames: u64 = todo.iter().map(|r| r.frames).sum();
    let estimate_s = todo_frames as f64 / (fps_per_job * jobs.min(todo.len().max(1)) as f64);
    if args.dry_run {
        print_json(&json!({
            "event": "sweep_plan", "runs_to_do": todo.len(), "frames_to_do": todo_frames,
            "jobs": jobs, "fps_per_job": fps_per_job.round(), "estimated_wall_s": estimate_s.round(),
        }));
        eprintln!(
            "[sweep] {} runs to do, {:.1}M frames, {jobs} at a time: about {} at {:.0} frames/s per run",
            todo.len(),
            todo_frames as f64 / 1e6,
            duration_text(estimate_s),
            fps_per_job
        );
        return Ok(());
    }
    let exe = std::env::current_exe().context("locating this executable")?;
    Sweep::new(exe, &args, jobs, todo, fps_per_job).run()
}

/// Resolves every config x seed before anything runs, so a bad config changes nothing.
fn plan(args: &SweepArgs) -> anyhow::Result<Vec<Planned>> {
    let (overrides, paths): (Vec<&String>, Vec<&String>) =
        args.inputs.iter().partition(|s| s.contains('='));
    if paths.is_empty() {
        return Err(bad_input("sweep: no config given (configs/*.toml)"));
    }
    if args.seeds.is_empty() {
        return Err(bad_input("--seeds: no seed given"));
    }
    let mut planned: Vec<Planned> = Vec::new();
    for path in paths {
        for &seed in &args.seeds {
            let mut inputs = vec![path.clone()];
            inputs.extend(overrides.iter().map(|s| s.to_string()));
            inputs.push(format!("learner.seed={seed}"));
            inputs.push(format!("actors.seed={seed}"));
            let resolved = resolve::resolve(&inputs, resolve::Targets::default())
                .with_context(|| format!("sweep: {path} with seed {seed}"))?;
            let config = &resolved.config;
            if let Some(other) = planned
                .iter()
                .find(|p| p.name == config.name && p.config_path != *path)
            {
                return Err(bad_input(format!(
                    "{path} and {} both name their runs {:?}: run folders would collide",
                    other.config_path, config.name
                )));
            }
            if planned
                .iter()
                .any(|p| p.config_path == *path && p.seed == seed)
            {
                continue;
            }
            let toml = resolve::resolved_toml(config, None)?;
            planned.push(Planned {
                config_path: path.clone(),
                name: config.name.clone(),
                seed,
                frames: config.learner.total_frames,
                inputs,
                plan_sha256: hex::encode(sha2::Sha256::digest(toml.as_bytes())),
                dir: args.out.join(&config.name).join(format!("s{seed}")),
                archived: args
                    .archive
                    .as_ref()
                    .map(|a| a.join(&config.name).join(format!("s{seed}"))),
            });
        }
    }
    Ok(planned)
}

/// Reads a run folder's marker, or the archive's when the folder has none; a marker from a
/// different plan is refused (the folder holds another experiment's result, which a sweep
/// must not overwrite).
fn found(run: &Planned) -> anyhow::Result<Found> {
    let path = run.dir.join(MARKER);
    let path = match &run.archived {
        Some(archived) if !path.exists() && archived.join(MARKER).exists() => archived.join(MARKER),
        _ => path,
    };
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Found::ToDo);
    };
    let marker: Value = serde_json::from_str(&text)
        .map_err(|e| bad_input(format!("{}: not a sweep marker: {e}", path.display())))?;
    if marker["plan_sha256"] != run.plan_sha256.as_str() {
        return Err(bad_input(format!(
            "{}: made by a different config or overrides than {} seed {} now resolve to; \
             move it away or sweep into another --out",
            path.display(),
            run.config_path,
            run.seed
        )));
    }
    Ok(match marker["status"].as_str() {
        Some("done") => Found::Done(marker),
        _ => Found::FailedBefore,
    })
}

/// A run in progress.
struct Running {
    run: Planned,
    child: Child,
    started: Instant,
    attempt: u32,
    /// The frames of the child's latest `update` line.
    frames: Arc<AtomicU64>,
}

struct Sweep {
    exe: PathBuf,
    transport: &'static str,
    jobs: usize,
    queue: VecDeque<(Planned, u32)>,
    total_runs: usize,
    total_frames: u64,
    finished_runs: usize,
    finished_frames: u64,
    failed: Vec<String>,
    fps_per_job: f64,
    started: Instant,
    bar: Option<indicatif::ProgressBar>,
}

impl Sweep {
    fn new(
        exe: PathBuf,
        args: &SweepArgs,
        jobs: usize,
        todo: VecDeque<Planned>,
        fps_per_job: f64,
    ) -> Sweep {
        let total_frames = todo.iter().map(|r| r.frames).sum();
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total_frames);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "[sweep] {bar:40} {percent:>3}% {msg} | {per_sec} | ETA {eta}",
                )
                .expect("a valid template"),
            );
            bar
        });
        Sweep {
            exe,
            transport: match args.transport {
                TransportArg::Shm => "shm",
                TransportArg::Grpc => "grpc",
            },
            jobs,
            total_runs: todo.len(),
            queue: todo.into_iter().map(|r| (r, 1)).collect(),
            total_frames,
            finished_runs: 0,
            finished_frames: 0,
            failed: Vec::new(),
            fps_per_job,
            started: Instant::now(),
            bar,
        }
    }

    fn run(mut self) -> anyhow::Result<()> {
        self.say(format!(
            "[sweep] {} runs, {:.1}M frames, {} at a time",
            self.total_runs,
            self.total_frames as f64 / 1e6,
            self.jobs
        ));
        let mut running: Vec<Running> = Vec::new();
        loop {
            while running.len() < self.jobs
                && let Some((run, attempt)) = self.queue.pop_front()
            {
                running.push(self.start(run, attempt)?);
            }
            if running.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(250));
            let mut index = 0;
            while index < running.len() {
                match running[index].child.try_wait()? {
                    Some(status) => {
                        let finished = running.swap_remove(index);
                        let live: u64 = running
                            .iter()
                            .map(|r| r.frames.load(Ordering::Relaxed))
                            .sum();
                        self.finish(finished, status, live)?;
                    }
                    None => index += 1,
                }
            }
            if let Some(bar) = &self.bar {
                let live: u64 = running
                    .iter()
                    .map(|r| r.frames.load(Ordering::Relaxed))
                    .sum();
                bar.set_position((self.finished_frames + live).min(self.total_frames));
                bar.set_message(format!("{}/{} runs", self.finished_runs, self.total_runs));
            }
        }
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        let wall_s = self.started.elapsed().as_secs_f64();
        print_json(&json!({
            "event": "sweep", "runs": self.total_runs, "failed": self.failed,
            "frames": self.finished_frames, "wall_s": wall_s,
        }));
        eprintln!(
            "[sweep] finished {} of {} runs in {}",
            self.total_runs - self.failed.len(),
            self.total_runs,
            duration_text(wall_s)
        );
        if !self.failed.is_empty() {
            anyhow::bail!(
                "{} runs failed twice: {}",
                self.failed.len(),
                self.failed.join(", ")
            );
        }
        Ok(())
    }

    /// Starts one attempt in a clean run folder.
    fn start(&self, run: Planned, attempt: u32) -> anyhow::Result<Running> {
        if run.dir.exists() {
            std::fs::remove_dir_all(&run.dir)
                .with_context(|| format!("clearing the unfinished run {}", run.dir.display()))?;
        }
        std::fs::create_dir_all(&run.dir)
            .with_context(|| format!("creating {}", run.dir.display()))?;
        let stdout_log = std::fs::File::create(run.dir.join("train.jsonl"))?;
        let stderr_log = std::fs::File::create(run.dir.join("train.log"))?;
        let mut command = Command::new(&self.exe);
        command
            .arg("train")
            .args(&run.inputs)
            .arg("--run-dir")
            .arg(&run.dir)
            .arg("--transport")
            .arg(self.transport)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr_log);
        // A sweep that dies takes its runs with it (they restart on resume), rather than
        // leaving orphans that write into folders the next sweep clears.
        // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(&mut command, || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let mut child = command
            .spawn()
            .with_context(|| format!("starting {}", run.label()))?;
        let frames = Arc::new(AtomicU64::new(0));
        let stdout = child.stdout.take().context("child stdout")?;
        let seen = frames.clone();
        std::thread::spawn(move || copy_events(stdout, stdout_log, &seen));
        Ok(Running {
            run,
            child,
            started: Instant::now(),
            attempt,
            frames,
        })
    }

    /// Records a run that exited: marker, one line of progress, a retry if it failed first.
    fn finish(
        &mut self,
        running: Running,
        status: std::process::ExitStatus,
        live_frames: u64,
    ) -> anyhow::Result<()> {
        let Running {
            run,
            started,
            attempt,
            ..
        } = running;
        let wall_s = started.elapsed().as_secs_f64();
        let summary = std::fs::read_to_string(run.dir.join("summary.json"))
            .ok()
            .and_then(|text| serde_json::from_str::<Value>(&text).ok());
        let finished = status.success()
            && summary.as_ref().is_some_and(|s| {
                matches!(
                    s["reason"].as_str(),
                    Some("total_frames" | "target_return" | "target_test_return")
                )
            });
        if !finished {
            let why = format!(
                "{status}, reason {}; see {}",
                summary
                    .as_ref()
                    .and_then(|s| s["reason"].as_str())
                    .unwrap_or("none"),
                run.dir.join("train.log").display()
            );
            if attempt == 1 {
                self.say(format!(
                    "[sweep] {} failed ({why}): retrying once",
                    run.label()
                ));
                self.queue.push_front((run, 2));
                return Ok(());
            }
            write_marker(&run, "failed", wall_s, None)?;
            print_json(
                &json!({"event": "run_failed", "run": run.label(), "dir": run.dir, "why": why}),
            );
            self.finished_runs += 1;
            self.failed.push(run.label());
            self.say(format!(
                "[sweep {}/{}] {} failed twice ({why})",
                self.finished_runs,
                self.total_runs,
                run.label()
            ));
            return Ok(());
        }
        let summary = summary.unwrap_or_default();
        write_marker(&run, "done", wall_s, Some(&summary))?;
        if let Some(archived) = &run.archived {
            archive(&run.dir, archived).with_context(|| {
                format!("archiving {} into {}", run.label(), archived.display())
            })?;
        }
        let frames = summary["frames"].as_u64().unwrap_or(run.frames);
        self.finished_runs += 1;
        self.finished_frames += run.frames;
        print_json(
            &json!({"event": "run_done", "run": run.label(), "dir": run.dir, "wall_s": wall_s, "summary": summary}),
        );
        let window = match summary["return_mean100"].as_f64() {
            Some(ret) => format!("return {ret:.3} (full window)"),
            None => "no full window".to_owned(),
        };
        self.say(format!(
            "[sweep {}/{}] {}: {:.2}M frames in {:.0} s, {window}; ETA {}",
            self.finished_runs,
            self.total_runs,
            run.label(),
            frames as f64 / 1e6,
            wall_s,
            duration_text(self.eta_s(live_frames)),
        ));
        Ok(())
    }

    /// Remaining wall time: the frames left over this sweep's own rate (finished runs and
    /// the frames of the runs in progress) once it has one, the prior estimate before.
    fn eta_s(&self, live_frames: u64) -> f64 {
        let done = self.finished_frames + live_frames;
        let left = self.total_frames.saturating_sub(done) as f64;
        let elapsed = self.started.elapsed().as_secs_f64();
        if done > 0 && elapsed > 0.0 {
            left * elapsed / done as f64
        } else {
            left / (self.fps_per_job * self.jobs as f64)
        }
    }

    fn say(&self, line: String) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }
}

/// Copies the child's stdout into its log and keeps the latest `update` row's frames.
fn copy_events(stdout: std::process::ChildStdout, mut log: std::fs::File, frames: &AtomicU64) {
    for line in BufReader::new(stdout).lines() {
        let Ok(line) = line else { break };
        if line.starts_with("{\"event\":\"update\"")
            && let Ok(event) = serde_json::from_str::<Value>(&line)
            && let Some(n) = event["row"]["frames"].as_u64()
        {
            frames.store(n, Ordering::Relaxed);
        }
        let _ = writeln!(log, "{line}");
    }
}

/// Columns of a metrics row that the archive keeps: what figures and summaries read, and the
/// BC-only row. `wall_s` is rounded to 0.1 s (full precision triples the file).
const CURVE_COLUMNS: [&str; 10] = [
    "event",
    "frames",
    "return_mean100",
    "episodes_in_window",
    "test_return",
    "wall_s",
    "pretrain_eval_return",
    "pretrain_eval_success",
    "pretrain_eval_test_return",
    "pretrain_eval_episodes",
];

/// Copies a finished run's marker and config and writes its `curve.jsonl.gz`.
fn archive(dir: &std::path::Path, archived: &std::path::Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(archived)?;
    let text = std::fs::read_to_string(dir.join("metrics.jsonl"))?;
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let row: Value = serde_json::from_str(line)?;
        let mut kept: serde_json::Map<String, Value> = CURVE_COLUMNS
            .iter()
            .filter_map(|&key| Some((key.to_owned(), row.get(key)?.clone())))
            .collect();
        if let Some(wall) = kept.get("wall_s").and_then(Value::as_f64) {
            kept.insert("wall_s".into(), json!((wall * 10.0).round() / 10.0));
        }
        writeln!(gz, "{}", Value::Object(kept))?;
    }
    headstart_learner::checkpoint::write_atomic(&archived.join(CURVE_FILE), &gz.finish()?)?;
    std::fs::copy(dir.join("config.toml"), archived.join("config.toml"))?;
    // The marker last: an archive folder with a marker is complete.
    std::fs::copy(dir.join(MARKER), archived.join(MARKER))?;
    Ok(())
}

/// The archived curve of a run (`--archive`): metrics rows cut to [`CURVE_COLUMNS`].
pub const CURVE_FILE: &str = "curve.jsonl.gz";

fn write_marker(
    run: &Planned,
    status: &str,
    wall_s: f64,
    summary: Option<&Value>,
) -> anyhow::Result<()> {
    let marker = json!({
        "status": status,
        "config": run.config_path,
        "name": run.name,
        "seed": run.seed,
        "inputs": run.inputs,
        "plan_sha256": run.plan_sha256,
        "frames": summary.and_then(|s| s["frames"].as_u64()),
        "final_weights_sha256": final_weights(&run.dir),
        "wall_s": wall_s,
        "summary": summary,
    });
    let path = run.dir.join(MARKER);
    headstart_learner::checkpoint::write_atomic(&path, format!("{marker}\n").as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// The last metrics row's `weights_sha256`: two sweeps of the same plan can compare it.
fn final_weights(dir: &std::path::Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl")).ok()?;
    let last = text.lines().rev().find(|l| l.contains("weights_sha256"))?;
    let row: Value = serde_json::from_str(last).ok()?;
    row["weights_sha256"].as_str().map(str::to_owned)
}

fn print_json(value: &Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{value}");
    let _ = out.flush();
}

/// `1h 05m`, `12m 30s`, `45s`.
fn duration_text(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    match (s / 3600, (s % 3600) / 60, s % 60) {
        (0, 0, s) => format!("{s}s"),
        (0, m, s) => format!("{m}m {s:02}s"),
        (h, m, _) => format!("{h}h {m:02}m"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_a_person_writes_them() {
        assert_eq!(duration_text(45.2), "45s");
        assert_eq!(duration_text(750.0), "12m 30s");
        assert_eq!(duration_text(3900.0), "1h 05m");
    }

    #[test]
    fn a_marker_from_another_plan_is_refused() {
        let dir = std::env::temp_dir().join(format!("hs-sweep-marker-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(MARKER), r#"{"status":"done","plan_sha256":"abc"}"#).unwrap();
        let run = Planned {
            config_path: "configs/x.toml".into(),
            name: "x".into(),
            seed: 0,
            frames: 1,
            inputs: vec![],
            plan_sha256: "def".into(),
            dir: dir.clone(),
            archived: None,
        };
        let error = found(&run).err().expect("refused");
        assert!(super::super::is_bad_input(&error), "{error:#}");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
