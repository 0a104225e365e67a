//! `headstart learner`: the learner role of a distributed run, as a process. The service
//! itself is the learner crate's (`headstart_learner::service`: the cycle, checkpoints, the
//! version protocol); this turns the flags into its config, plugs in the BC-only
//! evaluation and a collection's exports (they need the actor's and the buffer server's
//! crates, which the learner crate does not import), and prints one JSON line per
//! [`LearnerEvent`] on stdout (`connected`, `resumed`, `pretrained`, `pretrain_eval`,
//! `published`, `republished`, `update`, `collected`, `stopped`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use headstart_envs::minigrid::Task;
use headstart_envs::procgen::Game;
use headstart_learner::service::{self, Hooks, LearnerEvent, ServiceConfig, ServiceError};
use headstart_learner::{Backend, BcConfig, LearnerConfig, PpoConfig};
use headstart_policy::ModelSpec;
use tokio_util::sync::CancellationToken;

use super::bad_input;

#[derive(Args, Debug)]
pub struct LearnerArgs {
    /// Buffer server address, `grpc://HOST:PORT`.
    #[arg(long)]
    pub server: String,
    /// Task the actors run (picks the network and the PPO preset of Table A).
    #[arg(long)]
    pub task: String,
    /// Frames per PPO update over all actors (MiniGrid 2,048; Procgen 16,384).
    #[arg(long, default_value_t = 2048)]
    pub steps_per_update: usize,
    /// Stop after this many updates.
    #[arg(long)]
    pub updates: Option<u64>,
    /// Stop once this many frames were trained on.
    #[arg(long, default_value_t = 10_000_000)]
    pub max_frames: u64,
    /// Seeds parameter init, minibatch shuffles and BC sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// BC steps before version 0 is published (paper 3,000 or 10,000).
    #[arg(long, default_value_t = 0)]
    pub pretrain_steps: usize,
    /// BC steps after every PPO update (paper 5; 0: PPO only).
    #[arg(long, default_value_t = 5)]
    pub bc_batches: usize,
    /// Rows per BC step.
    #[arg(long, default_value_t = 256)]
    pub bc_batch_size: usize,
    /// Override the preset's learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Override the preset's epochs per update.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override the preset's minibatches per epoch.
    #[arg(long)]
    pub minibatches: Option<usize>,
    /// Override the preset's discount (Table A: MiniGrid 0.99, Procgen 0.999).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// Which code runs the PPO and BC steps: auto (fused for the MiniGrid MLPs on the CPU,
    /// candle elsewhere), candle, or fused.
    #[arg(long, default_value = "auto", value_name = "auto|candle|fused")]
    pub backend: Backend,
    /// How long one NextRollout waits for missing actors before taking what is there.
    #[arg(long, default_value_t = 30_000)]
    pub rollout_timeout_ms: u32,
    /// Sync mode: never train on a partial batch; after the timeout ask again (for a run
    /// whose dead actors are restarted: it stays a function of its seed).
    #[arg(long)]
    pub require_full_batches: bool,
    /// Where `metrics.jsonl` and `checkpoints/latest.safetensors` go; a checkpoint found
    /// there is resumed from.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Start over even if `--run-dir` holds a checkpoint (it and `metrics.jsonl` are replaced).
    #[arg(long)]
    pub fresh: bool,
    /// The server's bearer token, when it has one.
    #[command(flatten)]
    pub token: crate::cmd::TokenArgs,
    #[command(flatten)]
    pub tls: crate::cmd::TlsArgs,
    /// After pre-training: episodes of the BC-only evaluation on each of --train-levels and
    /// --test-levels, sampled actions (0: none); printed and written to metrics.jsonl as
    /// the `pretrain_eval` row, before the first update's.
    #[arg(long, default_value_t = 100)]
    pub pretrain_eval_episodes: usize,
    /// Training levels `A..B` the BC-only evaluation plays (episode i: level A + i mod (B-A)).
    #[arg(long, default_value = "0..10000")]
    pub train_levels: String,
    /// Held-out test levels `A..B` the BC-only evaluation also plays.
    #[arg(long)]
    pub test_levels: Option<String>,
    /// The BC-only evaluation's env settings (the actors').
    #[command(flatten)]
    pub env: super::eval::EnvFlags,
    /// Collection (`headstart collect`): export the demos table the first time the
    /// training return exceeds each of these (ascending), ...
    #[arg(long, value_delimiter = ',')]
    pub collect_thresholds: Vec<f64>,
    /// ... as these dataset files, one per threshold.
    #[arg(long, value_delimiter = ',')]
    pub collect_files: Vec<PathBuf>,
    /// JSON every collected dataset's provenance carries (the command, the config).
    #[arg(long)]
    pub collect_provenance: Option<String>,
    /// BeBold intrinsic reward of this weight (the paper's O2Dlh collection: 0.005): PPO
    /// learns from (r + c r_int) / (1 + c); the episodes' returns stay extrinsic.
    #[arg(long)]
    pub bebold: Option<f32>,
}

/// The BC-only evaluation's settings (None: `--pretrain-eval-episodes 0`); bad flags are
/// bad input, checked before the learner starts.
pub(crate) fn pretrain_eval_settings(
    args: &LearnerArgs,
) -> anyhow::Result<Option<super::eval::PretrainEval>> {
    let env = super::eval::EnvSettings::parse(
        &args.task,
        args.env.rng.as_deref(),
        args.env.action_order.as_deref(),
        args.env.max_steps,
        args.env.distribution_mode.as_deref(),
    )?;
    super::eval::PretrainEval::parse(
        env,
        Some(&args.train_levels),
        args.test_levels.as_deref(),
        args.pretrain_eval_episodes,
        args.seed,
    )
}

fn learner_config(args: &LearnerArgs) -> anyhow::Result<LearnerConfig> {
    let (spec, mut ppo) = if args.task.starts_with("procgen:") {
        Game::from_task_id(&args.task).map_err(|e| bad_input(format!("--task: {e}")))?;
        (ModelSpec::procgen(), PpoConfig::procgen())
    } else {
        Task::from_id(&args.task).map_err(|e| bad_input(format!("--task: {e}")))?;
        (ModelSpec::minigrid(), PpoConfig::minigrid())
    };
    if let Some(lr) = args.lr {
        ppo.lr = lr;
    }
    if let Some(epochs) = args.epochs {
        ppo.epochs = epochs;
    }
    if let Some(minibatches) = args.minibatches {
        ppo.minibatches = minibatches;
    }
    if let Some(gamma) = args.gamma {
        ppo.gamma = gamma;
    }
    if args.steps_per_update == 0
        || ppo.minibatches == 0
        || !args.steps_per_update.is_multiple_of(ppo.minibatches)
    {
        return Err(bad_input(format!(
            "--steps-per-update {} must be a positive multiple of the {} minibatches",
            args.steps_per_update, ppo.minibatches
        )));
    }
    let config = LearnerConfig {
        spec,
        ppo,
        bc: BcConfig {
            batch_size: args.bc_batch_size,
            pretrain_steps: args.pretrain_steps,
            bc_batches: args.bc_batches,
        },
        seed: args.seed,
        backend: args.backend,
    };
    config.validate().map_err(|e| bad_input(e.to_string()))?;
    Ok(config)
}

/// The service's config and what is plugged into it; every bad flag is bad input.
pub(crate) fn service(args: LearnerArgs) -> anyhow::Result<(ServiceConfig, Hooks)> {
    let learner = learner_config(&args)?;
    if args.bebold.is_some_and(|c| !(c.is_finite() && c >= 0.0)) {
        return Err(bad_input("--bebold: a finite weight >= 0"));
    }
    let pretrain_eval = pretrain_eval_settings(&args)?;
    let collector = super::collect::Collector::from_flags(
        &args.collect_thresholds,
        &args.collect_files,
        args.collect_provenance.as_deref(),
    )?;
    headstart_proto::client::endpoint_uri(&args.server).map_err(|e| bad_input(e.to_string()))?;
    let hooks = Hooks {
        pretrain_eval: pretrain_eval.map(|eval| Box::new(eval) as _),
        collection: collector.map(|collector| Box::new(collector) as _),
    };
    let config = ServiceConfig {
        server: args.server,
        client: args.tls.options(&args.token)?,
        learner,
        steps_per_update: args.steps_per_update,
        updates: args.updates,
        max_frames: args.max_frames,
        rollout_timeout_ms: args.rollout_timeout_ms,
        require_full_batches: args.require_full_batches,
        run_dir: args.run_dir,
        fresh: args.fresh,
        bebold: args.bebold,
    };
    Ok((config, hooks))
}

pub fn run(args: LearnerArgs) -> anyhow::Result<()> {
    let (config, hooks) = service(args)?;
    // The MiniGrid MLP's minibatches are small: one math thread is faster (bench train:
    // 12.3k vs 8.9k frames/s end to end). The Procgen IMPALA net keeps candle's default pool.
    if matches!(config.learner.spec, ModelSpec::MinigridMlp { .. }) {
        super::default_to_one_math_thread();
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    runtime.block_on(serve(config, hooks))
}

async fn serve(config: ServiceConfig, hooks: Hooks) -> anyhow::Result<()> {
    let shutdown = CancellationToken::new();
    tokio::spawn(super::cancel_on_signal(shutdown.clone()));
    let (events, mut receiver) = tokio::sync::mpsc::unbounded_channel();
    let printer = tokio::spawn(async move {
        while let Some(event) = receiver.recv().await {
            print(&event);
        }
    });
    let served = service::run(config, hooks, shutdown, Some(events)).await;
    printer.await.context("event printer")?;
    served.map_err(classify)
}

fn print(event: &LearnerEvent) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{}", service::to_line(event));
    let _ = out.flush();
}

/// A checkpoint the learner cannot resume is the user's to fix (exit code 2).
fn classify(error: ServiceError) -> anyhow::Error {
    match error {
        ServiceError::Resume(_) => bad_input(error.to_string()),
        error => anyhow::Error::new(error),
    }
}
