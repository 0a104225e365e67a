//! `headstart train [CONFIG.toml] [section.key=value ...]` (no `--serial`): a whole
//! distributed run on this machine. Spawns this executable as the buffer server (its
//! `ready` line gives the address), submits the config's demos, then the learner and
//! `actors.count` actors (global first slots, so the split is deterministic), and stops
//! them all at `learner.total_frames`, at `--target-return`, or on Ctrl-C / SIGTERM.
//!
//! Leaves in `runs/<name>/` (or `--run-dir`): `config.toml` (resolved; a first comment names
//! the transport), `buffer-server.toml`, `metrics.jsonl` (written by the learner itself: its
//! rows plus `actors_alive`, `demo_rows`, `policy_lag_*`, `test_return`, `wall_s`),
//! `checkpoints/latest.safetensors`, `curve.png` (return_mean100 against frames),
//! `summary.json` and `logs/<role>.log`. Stdout carries JSON lines (`spawned` with pids,
//! `update`, `restarted`, `stopped`); stderr one progress line per update.
//!
//! Determinism (sync mode): bit-identical weights after every update run to run, across
//! actor splits of the same global slots, and against `--serial` with the same slots, BC
//! pre-training and concurrent BC included (`tests/determinism.rs`, `tests/train.rs`; the
//! README's "Determinism" section says why and what is not covered), and over kills of any
//! role: actors keep their slots' state in `actor-state/` and take it up when restarted, the
//! learner never trains on a partial batch (`--require-full-batches`) and resumes under its
//! checkpoint's version, and the server drops resent rollouts and episodes. `--chaos SEED`
//! kills roles on purpose ([`chaos`]).

mod chaos;
mod children;
pub(crate) mod plan;
pub(crate) mod resolve;
pub(crate) mod resume;
mod supervise;
pub(crate) mod tls;

use std::path::Path;

use anyhow::Context;
use serde_json::json;

use super::collect::{self, CollectArgs, Threshold};
use super::train::{TrainArgs, TransportArg};

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    if args.task.is_some() || args.demos.is_some() {
        return Err(super::bad_input(
            "--task and --demos belong to --serial; without it, give a config and overrides \
             such as env.task=DoorKey-5x5",
        ));
    }
    let targets = resolve::Targets {
        train_return: args.target_return,
        test_return: args.target_test_return,
    };
    let resolved = resolve::resolve(&args.inputs, targets)?;
    let chaos = args
        .chaos
        .map(|seed| chaos::Chaos::new(seed, &args.chaos_pause_ms))
        .transpose()?;
    let service = Service {
        listen: &args.listen,
        transport: args.transport,
        run_dir: args.run_dir.as_deref(),
        tls: &args.tls,
        chaos,
        resume: args.resume,
    };
    service.run(resolved, Vec::new(), json!({}))?;
    Ok(())
}

/// `headstart collect`: the service with the learner exporting the table at thresholds.
pub fn collect(args: CollectArgs) -> anyhow::Result<()> {
    let resolved = resolve::resolve(&args.inputs, resolve::Targets::default())?;
    let config = &resolved.config;
    if !config.learner.concurrent || config.dataset().is_some() {
        return Err(super::bad_input(format!(
            "{}: collection is the paper's RAPID stage: learner.concurrent = true and no \
             demos.dataset (configs/rapid-*.toml)",
            config.name
        )));
    }
    let thresholds = collect::plan_thresholds(&config.env.task, &args.thresholds, &args.out_dir)?;
    let provenance = json!({
        "collected_by": "headstart collect",
        "task": config.env.task,
        "config": config.name,
        "seed": config.learner.seed,
        "actors_seed": config.actors.seed,
        "commit": collect::build_commit(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
    });
    let service = Service {
        listen: &args.listen,
        transport: args.transport,
        run_dir: args.run_dir.as_deref(),
        tls: &args.tls,
        chaos: None,
        resume: false,
    };
    let outcome = service.run(resolved, thresholds.clone(), provenance)?;
    let made: Vec<&str> = outcome
        .collected
        .iter()
        .map(|collected| collected.file.as_str())
        .collect();
    let missing: Vec<String> = thresholds
        .iter()
        .filter(|t| !made.contains(&t.file.display().to_string().as_str()))
        .map(|t| format!("{} ({})", t.value, t.file.display()))
        .collect();
    if !missing.is_empty() {
        eprintln!(
            "[collect] never reached within {} frames: {}",
            outcome.frames,
            missing.join(", ")
        );
    }
    Ok(())
}

/// Where and how the service runs.
struct Service<'a> {
    listen: &'a str,
    transport: TransportArg,
    run_dir: Option<&'a Path>,
    tls: &'a tls::ServiceTlsArgs,
    /// `--chaos`: kill roles on purpose.
    chaos: Option<chaos::Chaos>,
    /// `--resume`: continue the run in the run dir (its checkpoint, table and actor state).
    resume: bool,
}

impl Service<'_> {
    /// Runs `resolved` to its end and writes `curve.png` and `summary.json`.
    fn run(
        self,
        resolved: resolve::Resolved,
        collect: Vec<Threshold>,
        provenance: serde_json::Value,
    ) -> anyhow::Result<supervise::Outcome> {
        let listen = self.listen.strip_prefix("grpc://").unwrap_or(self.listen);
        listen
            .parse::<std::net::SocketAddr>()
            .map_err(|_| super::bad_input(format!("--listen {listen:?}: expected HOST:PORT")))?;
        let run_dir = resolve::run_dir(&resolved.config, self.run_dir);
        let shm = resolve::uplink_name(self.transport, &run_dir);
        let resolved_toml = resolve::resolved_toml(&resolved.config, shm.as_deref())?;
        let resolved_path = run_dir.join("config.toml");
        if self.resume {
            resume::check(&run_dir, &resolved_toml)?;
        } else {
            std::fs::create_dir_all(&run_dir)
                .with_context(|| format!("creating run dir {}", run_dir.display()))?;
            // A new run starts from an empty table, not from a previous run's snapshot
            // here, and its actors from their seeds, not from a previous run's slots.
            for state in [supervise::BUFFER_DATA, supervise::ACTOR_STATE] {
                let dir = run_dir.join(state);
                if dir.exists() {
                    std::fs::remove_dir_all(&dir)
                        .with_context(|| format!("clearing {}", dir.display()))?;
                }
            }
        }
        // Also on a resume: the transport comment names this launch's shm uplink.
        std::fs::write(&resolved_path, &resolved_toml)
            .with_context(|| format!("writing {}", resolved_path.display()))?;
        let tls = self.tls.plan(&run_dir)?;
        let title = resolved.config.name.clone();
        let launch = supervise::Launch {
            config: resolved.config,
            targets: resolved.targets,
            run_dir: run_dir.clone(),
            listen: listen.to_owned(),
            exe: std::env::current_exe().context("locating this executable")?,
            shm,
            collect: collect.clone(),
            provenance,
            tls,
            chaos: self.chaos,
            resume: self.resume,
        };
        // One thread: the children's PR_SET_PDEATHSIG follows the thread that spawned them.
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .context("starting the tokio runtime")?;
        let mut outcome = runtime.block_on(supervise::run(launch))?;
        if self.resume {
            // This launch saw only the rows after the checkpoint; the learner's
            // metrics.jsonl holds the whole run.
            let metrics = run_dir.join("metrics.jsonl");
            outcome.curve = super::plot::read_curve(&metrics)?;
            outcome.test_curve = super::plot::read_test_curve(&metrics)?;
        }
        let curve = run_dir.join("curve.png");
        super::plot::write_curve(&outcome.curve, &outcome.test_curve, &title, &curve)?;
        let mut summary = json!({
            "event": "stopped",
            "reason": outcome.reason,
            "run_dir": run_dir.display().to_string(),
            "updates": outcome.updates,
            "frames": outcome.frames,
            "return_mean100": outcome.return_mean100,
            "episodes_in_window": outcome.episodes_in_window,
            "episodes_total": outcome.episodes_total,
            "test_return": outcome.test_return,
            "time_to_target_s": outcome.time_to_target_s,
        });
        if !collect.is_empty() {
            summary["collected"] = outcome
                .collected
                .iter()
                .map(|c| {
                    json!(headstart_learner::service::LearnerEvent::Collected(
                        c.clone()
                    ))
                })
                .collect();
        }
        std::fs::write(run_dir.join("summary.json"), format!("{summary}\n"))?;
        supervise::print(&summary);
        Ok(outcome)
    }
}
