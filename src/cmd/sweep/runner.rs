//! The planned runs, `--jobs` at a time: the sweep's state, its loop, and one attempt of a
//! run as a child `headstart train` whose events are copied into the run folder.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde_json::{Value, json};

use super::SweepArgs;
use super::planned::Planned;
use super::progress::{duration_text, print_json};
use crate::cmd::train::TransportArg;
use crate::cmd::train_service::resume::resumable;

/// A run in progress.
pub(super) struct Running {
    pub(super) run: Planned,
    child: Child,
    pub(super) started: Instant,
    pub(super) attempt: u32,
    /// The frames of the child's latest `update` line.
    frames: Arc<AtomicU64>,
}

pub(super) struct Sweep {
    exe: PathBuf,
    transport: &'static str,
    pub(super) jobs: usize,
    pub(super) queue: VecDeque<(Planned, u32)>,
    pub(super) total_runs: usize,
    pub(super) total_frames: u64,
    pub(super) finished_runs: usize,
    pub(super) finished_frames: u64,
    pub(super) failed: Vec<String>,
    pub(super) fps_per_job: f64,
    pub(super) started: Instant,
    /// Held for its drop, which clears the bar.
    pub(super) _bar: crate::cmd::progress::Progress,
}

impl Sweep {
    pub(super) fn new(
        exe: PathBuf,
        args: &SweepArgs,
        jobs: usize,
        todo: VecDeque<Planned>,
        fps_per_job: f64,
    ) -> Sweep {
        let total_frames = todo.iter().map(|r| r.frames).sum();
        let bar = crate::cmd::progress::start("sweep", total_frames, "frames");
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
            _bar: bar,
        }
    }

    pub(super) fn run(mut self) -> anyhow::Result<()> {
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
            let live: u64 = running
                .iter()
                .map(|r| r.frames.load(Ordering::Relaxed))
                .sum();
            crate::cmd::progress::set(
                self.finished_frames + live,
                format!("{}/{} runs", self.finished_runs, self.total_runs),
            );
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

    /// Starts one attempt: the first continues an unfinished run that checkpointed (a
    /// killed sweep, a lost session: `train --resume`, which refuses a run of another
    /// config), any other starts in a clean run folder.
    fn start(&self, run: Planned, attempt: u32) -> anyhow::Result<Running> {
        let resume = attempt == 1 && resumable(&run.dir);
        if resume {
            self.say(format!(
                "[sweep] {}: resuming from its checkpoint",
                run.label()
            ));
        } else if run.dir.exists() {
            std::fs::remove_dir_all(&run.dir)
                .with_context(|| format!("clearing the unfinished run {}", run.dir.display()))?;
        }
        std::fs::create_dir_all(&run.dir)
            .with_context(|| format!("creating {}", run.dir.display()))?;
        let log = |name: &str| {
            std::fs::OpenOptions::new()
                .create(true)
                .write(true)
                .append(resume)
                .truncate(!resume)
                .open(run.dir.join(name))
        };
        let stdout_log = log("train.jsonl")?;
        let stderr_log = log("train.log")?;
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
        if resume {
            command.arg("--resume");
        }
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
