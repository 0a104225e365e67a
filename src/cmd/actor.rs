//! `headstart actor`: one actor process (actor crate). Steps `--envs` envs of `--task` with
//! the latest weights from the buffer server and streams rollouts and episodes to it (over
//! gRPC, or with `--shm NAME` over the server's shared-memory uplink); with
//! `--evaluator` it plays `--test-levels` instead and reports test return and success.
//!
//! Prints one JSON line per event on stdout: `started`, `connected`, `weights`, `rollout`,
//! `evaluation`, `disconnected`, and `stopped` (with the report) after a clean shutdown
//! (SIGINT/SIGTERM, or `--max-rollouts`/`--max-evaluations` reached).

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use headstart_actor::{ActorConfig, ActorError, Backoff, Role, SyncMode};
use headstart_envs::EnvError;
use headstart_envs::procgen::ProcgenError;
use serde_json::json;
use tokio_util::sync::CancellationToken;

use super::bad_input;

#[derive(Args, Debug)]
pub struct ActorArgs {
    /// Buffer server address, `grpc://HOST:PORT`.
    #[arg(long)]
    pub server: String,
    /// MiniGrid task id or alias (`O1Dlhb`), or `procgen:<game>`.
    #[arg(long)]
    pub task: String,
    /// Envs this process steps.
    #[arg(long, default_value_t = 1)]
    pub envs: usize,
    /// This actor's id (unique in the run).
    #[arg(long, default_value_t = 0)]
    pub actor_id: u32,
    /// Global slot of the first env (default: actor id x envs).
    #[arg(long)]
    pub first_slot: Option<u32>,
    /// Run seed (levels and actions derive from it and the global env slot).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Steps per env in one rollout chunk (the learner's steps_per_update / all envs).
    #[arg(long, default_value_t = 128)]
    pub steps: usize,
    /// sync: wait for version v+1 after a rollout of v; async: act with the newest weights.
    #[arg(long, default_value = "sync", value_name = "sync|async")]
    pub mode: SyncMode,
    /// Training levels `A..B` (seeds A to B-1).
    #[arg(long, default_value = "0..10000")]
    pub train_levels: String,
    /// Level RNG backend: numpy (minigrid 3.x) or gym021 (the paper's levels).
    #[arg(long, default_value = "numpy")]
    pub rng: String,
    /// Action order: upstream (Farama) or paper.
    #[arg(long, default_value = "upstream")]
    pub action_order: String,
    /// MiniGrid episode time limit instead of the task's (e.g. the paper's 480 on MN12S10).
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// Procgen level distribution: easy (the paper's), hard, extreme, memory, exploration.
    #[arg(long)]
    pub distribution_mode: Option<String>,
    /// Evaluate on --test-levels instead of producing rollouts.
    #[arg(long)]
    pub evaluator: bool,
    /// Test levels `A..B` of an evaluator (disjoint from --train-levels).
    #[arg(long)]
    pub test_levels: Option<String>,
    /// Episodes per env and evaluation.
    #[arg(long, default_value_t = 10)]
    pub eval_episodes: usize,
    /// Stop after this many accepted rollout chunks.
    #[arg(long)]
    pub max_rollouts: Option<u64>,
    /// Stop after this many evaluations.
    #[arg(long)]
    pub max_evaluations: Option<u64>,
    /// Milliseconds between heartbeats.
    #[arg(long, default_value_t = 1000)]
    pub heartbeat_ms: u64,
    /// Longest reconnect delay in milliseconds (delays start at 100 ms and double).
    #[arg(long, default_value_t = 5000)]
    pub max_backoff_ms: u64,
    /// Send episodes and rollout chunks over the buffer server's shared-memory uplink, the
    /// NAME it was started with (`buffer-server --shm NAME`, same host and IPC namespace);
    /// heartbeats acknowledge them, weights and control stay on gRPC. Default: all gRPC.
    #[arg(long, value_name = "NAME")]
    pub shm: Option<String>,
    /// Rollout actors (MiniGrid, sync mode): keep the env slots' state in DIR after every
    /// rollout and take it up on start, so a restarted actor goes on exactly where the
    /// last one stood (`DIR/actor-state.bin`; remove it to start the slots over).
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// The server's bearer token, when it has one.
    #[command(flatten)]
    pub token: crate::cmd::TokenArgs,
    #[command(flatten)]
    pub tls: crate::cmd::TlsArgs,
}

pub(crate) fn config(args: &ActorArgs) -> anyhow::Result<ActorConfig> {
    let mut config = ActorConfig::rollout(
        &args.server,
        &args.task,
        args.envs,
        args.actor_id,
        args.seed,
    );
    config.first_slot = args.first_slot;
    config.client = args.tls.options(&args.token)?;
    config.shm = args.shm.clone();
    config.train_levels = super::parse_levels("--train-levels", &args.train_levels)?;
    config.rng = args
        .rng
        .parse()
        .map_err(|e: EnvError| bad_input(e.to_string()))?;
    config.action_order = args
        .action_order
        .parse()
        .map_err(|e: EnvError| bad_input(e.to_string()))?;
    config.max_steps = args.max_steps;
    config.distribution_mode = args
        .distribution_mode
        .as_deref()
        .map(str::parse)
        .transpose()
        .map_err(|e: ProcgenError| bad_input(format!("--distribution-mode: {e}")))?;
    config.mode = args.mode;
    config.heartbeat_interval = Duration::from_millis(args.heartbeat_ms.max(1));
    config.backoff = Backoff {
        max: Duration::from_millis(args.max_backoff_ms.max(100)),
        ..Backoff::default()
    };
    config.state_dir = args.state_dir.clone();
    config.role = if args.evaluator {
        if args.state_dir.is_some() {
            return Err(bad_input(
                "--state-dir belongs to rollout actors: an evaluator has no state to keep",
            ));
        }
        let Some(levels) = &args.test_levels else {
            return Err(bad_input("--evaluator needs --test-levels A..B"));
        };
        Role::Evaluator {
            test_levels: super::parse_levels("--test-levels", levels)?,
            episodes_per_slot: args.eval_episodes,
            max_evaluations: args.max_evaluations,
        }
    } else {
        if args.test_levels.is_some() {
            return Err(bad_input("--test-levels needs --evaluator"));
        }
        Role::Rollout {
            steps: args.steps,
            max_rollouts: args.max_rollouts,
        }
    };
    config.validate().map_err(classify)?;
    Ok(config)
}

/// Errors that mean the command line was wrong exit with code 2.
fn classify(error: ActorError) -> anyhow::Error {
    match &error {
        ActorError::Config(_)
        | ActorError::Address(_)
        | ActorError::Env(EnvError::UnknownTask(_) | EnvError::InvalidOption { .. }) => {
            bad_input(error.to_string())
        }
        _ => anyhow::Error::new(error),
    }
}

pub fn run(args: ActorArgs) -> anyhow::Result<()> {
    let config = config(&args)?;
    super::default_to_one_math_thread();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    runtime.block_on(serve(config))
}

fn print(value: &serde_json::Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{value}");
    let _ = out.flush();
}

async fn serve(config: ActorConfig) -> anyhow::Result<()> {
    let shutdown = CancellationToken::new();
    tokio::spawn(super::cancel_on_signal(shutdown.clone()));
    let first_slot = config.first_slot().map_err(classify)?;
    print(&json!({
        "event": "started",
        "actor_id": config.actor_id,
        "task": config.task,
        "env_slots": (first_slot..first_slot + config.num_envs as u32).collect::<Vec<_>>(),
        "evaluator": matches!(config.role, Role::Evaluator { .. }),
    }));
    let (events, mut receiver) = tokio::sync::mpsc::unbounded_channel();
    let printer = tokio::spawn(async move {
        while let Some(event) = receiver.recv().await {
            print(&serde_json::to_value(&event).unwrap_or_default());
        }
    });
    let report = headstart_actor::run_with_events(config, shutdown, Some(events)).await;
    printer.await.context("event printer")?;
    let report = report.map_err(classify)?;
    print(&json!({"event": "stopped", "report": report}));
    Ok(())
}
