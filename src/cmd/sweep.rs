//! `headstart sweep CONFIG... [section.key=value ...] --seeds 0,1,2 --out DIR [--jobs N]`:
//! every config x seed as one `headstart train` run (the service: the only mode that takes
//! a run config, and bit-identical to `--serial` in sync mode), `--jobs` at a time.
//!
//! Each run lives in `DIR/<config name>/s<seed>/` (the train run dir: `metrics.jsonl`,
//! `summary.json`, `curve.png`, `logs/`), with the child's stdout in `train.jsonl`, its stderr
//! in `train.log`, and `sweep-run.json` written only once the run finished as planned. That
//! marker is what makes the sweep resumable: a finished run (same resolved config, hash in
//! the marker) is skipped, an unfinished one (killed sweep, machine lost) goes on from its
//! last checkpoint (`train --resume`; a MiniGrid sync run ends with the weights it would
//! have had uninterrupted) or, with none yet, starts again from scratch in a clean folder.
//! A failed run is retried once, from scratch, then reported; the sweep goes on with the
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

mod archive;
mod marker;
mod planned;
mod progress;
mod runner;
#[cfg(test)]
mod tests;

use std::collections::VecDeque;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde_json::json;

use super::bad_input;
use super::train::TransportArg;
use archive::archive;
use marker::{Found, MARKER, found};
use planned::plan;
use progress::{duration_text, print_json};
use runner::Sweep;

pub use archive::CURVE_FILE;

/// Frames per second one sweep job sustains on the 2-core development machine with
/// `--jobs 2` (MiniGrid, 1 actor x 1 env, sync; docs/BENCHMARKS.md, "sweep"): the estimate
/// before the sweep has timed any run of its own.
const DEFAULT_FPS_PER_JOB: f64 = 25_000.0;

/// How many runs a sweep starts at once unless `--jobs` says: measured on the 2-core
/// development machine (docs/BENCHMARKS.md, "sweep"), two 1-env sync runs side by side
/// finish in less wall time than one after the other; a third only slows the other two.
const DEFAULT_JOBS: usize = 2;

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
