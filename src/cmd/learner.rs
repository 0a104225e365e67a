//! `headstart learner`: the learner role of a distributed run. Publishes version 0, then per
//! update: takes the rollout batch of the current version from the buffer server
//! (`NextRollout`), runs the PPO epochs, then `--bc-batches` BC steps on rows sampled from
//! the server's demos table, and publishes version v+1 (ARCHITECTURE.md, "The cycle").
//! Optional BC pre-training (`--pretrain-steps`) runs before version 0 is published.
//!
//! Prints one JSON line per event on stdout (`connected`, `pretrained`, `published`,
//! `update`, `stopped`); with `--run-dir` the `update` rows also go to `metrics.jsonl`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use candle_core::Device;
use clap::Args;
use headstart_actor::client::{Client, connect};
use headstart_envs::minigrid::Task;
use headstart_envs::procgen::Game;
use headstart_learner::{BcConfig, DemoBatch, Learner, LearnerConfig, PpoConfig};
use headstart_policy::ModelSpec;
use headstart_proto::v1::{NextRolloutRequest, SampleDemosRequest, StatsRequest, WeightsChunk};
use serde_json::{Value, json};
use tokio_util::sync::CancellationToken;
use tonic::Code;

use super::bad_input;
use super::learner_batch::{Prefetched, rollout_from_batch};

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
    /// How long one NextRollout waits for missing actors before taking what is there.
    #[arg(long, default_value_t = 30_000)]
    pub rollout_timeout_ms: u32,
    /// Where `metrics.jsonl` goes.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Bearer token for the server's write calls.
    #[arg(long, env = "HEADSTART_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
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
    };
    config.validate().map_err(|e| bad_input(e.to_string()))?;
    headstart_actor::client::endpoint_uri(&args.server).map_err(|e| bad_input(e.to_string()))?;
    Ok(config)
}

pub fn run(args: LearnerArgs) -> anyhow::Result<()> {
    let config = learner_config(&args)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    runtime.block_on(serve(args, config))
}

fn print(value: &Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{value}");
    let _ = out.flush();
}

/// Connects, retrying with backoff (100 ms doubling to 5 s) while the server is not up.
async fn connect_with_backoff(
    args: &LearnerArgs,
    shutdown: &CancellationToken,
) -> anyhow::Result<Option<Client>> {
    let mut delay = Duration::from_millis(100);
    loop {
        match connect(&args.server, args.token.as_deref()).await {
            Ok(client) => return Ok(Some(client)),
            Err(error @ headstart_actor::ActorError::Connect { .. }) => {
                tracing::warn!(%error, retry_in_ms = delay.as_millis() as u64, "buffer server unreachable");
            }
            Err(error) => return Err(error.into()),
        }
        tokio::select! {
            _ = tokio::time::sleep(delay) => {}
            _ = shutdown.cancelled() => return Ok(None),
        }
        delay = (delay * 2).min(Duration::from_secs(5));
    }
}

/// Publishes the current weights; returns (version, sha256 of the safetensors bytes).
async fn publish(client: &mut Client, learner: &Learner) -> anyhow::Result<(u64, String)> {
    use sha2::Digest;
    let version = learner.counters().updates;
    let blob = bytes::Bytes::from(learner.weights_bytes()?);
    let sha256 = hex::encode(sha2::Sha256::digest(&blob));
    let total_len = blob.len() as u64;
    const CHUNK: usize = 1 << 20;
    let chunks: Vec<WeightsChunk> = (0..blob.len().div_ceil(CHUNK))
        .map(|i| WeightsChunk {
            version,
            model_spec: (i == 0).then(|| headstart_proto::v1::ModelSpec {
                architecture: match learner.config().spec {
                    ModelSpec::MinigridMlp { .. } => "minigrid-mlp".into(),
                    ModelSpec::Impala { .. } => "impala".into(),
                },
                num_actions: learner.config().spec.num_actions() as u32,
                ..Default::default()
            }),
            offset: (i * CHUNK) as u64,
            total_len,
            data: blob.slice(i * CHUNK..((i + 1) * CHUNK).min(blob.len())),
        })
        .collect();
    let ack = client
        .publish_weights(tokio_stream::iter(chunks))
        .await
        .with_context(|| format!("publishing weights version {version}"))?;
    Ok((ack.into_inner().version, sha256))
}

/// `count` BC batches from the server's demos table; None when the table is empty.
async fn fetch_demos(
    client: &mut Client,
    config: &LearnerConfig,
    first_step: u64,
    count: usize,
) -> anyhow::Result<Option<Prefetched>> {
    let mut batches = Vec::with_capacity(count);
    for k in 0..count as u64 {
        // One seed per BC step, from the run seed: the draws are reproducible.
        let seed = config.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (first_step + k);
        let request = SampleDemosRequest {
            batch_size: config.bc.batch_size as u32,
            seed,
        };
        match client.sample_demos(request).await {
            Ok(reply) => {
                let reply = reply.into_inner();
                batches.push(DemoBatch {
                    obs: reply.observations.to_vec(),
                    actions: reply.actions.to_vec(),
                });
            }
            Err(status) if status.code() == Code::FailedPrecondition => return Ok(None),
            Err(status) => return Err(anyhow::anyhow!("SampleDemos: {status}")),
        }
    }
    Ok(Some(Prefetched::new(config.spec.obs_len(), batches)))
}

/// Runs `steps` BC steps on fetched rows (in groups, so memory stays small); returns the
/// mean loss, or None when the demos table is empty.
async fn bc_phase(
    client: &mut Client,
    mut learner: Learner,
    steps: usize,
) -> anyhow::Result<(Learner, Option<f64>)> {
    let mut total = 0.0;
    let mut done = 0;
    while done < steps {
        let group = (steps - done).min(100);
        let first = learner.counters().bc_steps;
        let Some(mut demos) = fetch_demos(client, learner.config(), first, group).await? else {
            return Ok((learner, None));
        };
        let (back, loss) = tokio::task::spawn_blocking(move || {
            let loss = learner.bc_steps(&mut demos, group);
            (learner, loss)
        })
        .await?;
        learner = back;
        total += loss? * group as f64;
        done += group;
    }
    Ok((learner, (steps > 0).then(|| total / steps as f64)))
}

async fn serve(args: LearnerArgs, config: LearnerConfig) -> anyhow::Result<()> {
    let shutdown = CancellationToken::new();
    tokio::spawn(super::actor::cancel_on_signal(shutdown.clone()));
    let mut metrics = match &args.run_dir {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let path = dir.join("metrics.jsonl");
            Some(
                std::fs::File::create(&path)
                    .with_context(|| format!("creating {}", path.display()))?,
            )
        }
        None => None,
    };
    let Some(mut client) = connect_with_backoff(&args, &shutdown).await? else {
        return Ok(());
    };
    print(&json!({"event": "connected", "server": args.server}));
    let mut learner = Learner::new(config.clone(), &Device::Cpu)?;
    if args.pretrain_steps > 0 {
        let (back, loss) = tokio::select! {
            pretrained = bc_phase(&mut client, learner, args.pretrain_steps) => pretrained?,
            // Pre-training takes thousands of steps: a stop request must not wait for them.
            _ = shutdown.cancelled() => return Ok(()),
        };
        learner = back;
        let Some(loss) = loss else {
            anyhow::bail!(
                "--pretrain-steps needs demonstrations, the server's demos table is empty"
            );
        };
        print(&json!({"event": "pretrained", "steps": args.pretrain_steps, "bc_loss": loss}));
    }
    let (version, sha256) = publish(&mut client, &learner).await?;
    print(&json!({"event": "published", "version": version, "weights_sha256": sha256}));
    loop {
        let counters = learner.counters();
        if args.updates.is_some_and(|n| counters.updates >= n) || counters.frames >= args.max_frames
        {
            break;
        }
        let request = NextRolloutRequest {
            version: counters.updates,
            steps: args.steps_per_update as u32,
            timeout_ms: args.rollout_timeout_ms,
        };
        let batch = tokio::select! {
            reply = client.next_rollout(request) => reply.context("NextRollout")?.into_inner(),
            _ = shutdown.cancelled() => break,
        };
        if batch.chunks.is_empty() {
            tracing::warn!(
                version = counters.updates,
                "no rollouts arrived before the timeout; waiting again"
            );
            continue;
        }
        let rollout = rollout_from_batch(&batch, config.spec.obs_len())?;
        let (back, stats) = tokio::task::spawn_blocking(move || {
            let stats = learner.ppo_update(&rollout);
            (learner, stats)
        })
        .await?;
        learner = back;
        let stats = stats?;
        let (back, bc_loss) = bc_phase(&mut client, learner, args.bc_batches).await?;
        learner = back;
        let (version, sha256) = publish(&mut client, &learner).await?;
        let server = client
            .stats(StatsRequest {})
            .await
            .context("Stats")?
            .into_inner();
        let after = learner.counters();
        let row = json!({
            "event": "update",
            "update": after.updates,
            "policy_version": counters.updates,
            "published": version,
            "weights_sha256": sha256,
            "frames": after.frames,
            "chunks": batch.chunks.len(),
            "steps": rollout_steps(&batch),
            "timed_out": batch.timed_out,
            "dropped_stale": batch.dropped_stale,
            "policy_loss": stats.policy_loss,
            "value_loss": stats.value_loss,
            "entropy": stats.entropy,
            "approx_kl": stats.approx_kl,
            "clipfrac": stats.clipfrac,
            "explained_variance": headstart_learner::metrics::finite(stats.explained_variance),
            "bc_loss": bc_loss,
            "bc_steps": after.bc_steps,
            "return_mean100": server.return_mean100,
            "demo_rows": server.demo_rows,
        });
        if let Some(file) = metrics.as_mut() {
            writeln!(file, "{row}").context("writing metrics.jsonl")?;
        }
        print(&row);
    }
    let counters = learner.counters();
    print(&json!({
        "event": "stopped",
        "updates": counters.updates,
        "frames": counters.frames,
        "bc_steps": counters.bc_steps,
    }));
    Ok(())
}

fn rollout_steps(batch: &headstart_proto::v1::RolloutBatch) -> u64 {
    batch
        .chunks
        .iter()
        .map(|c| u64::from(c.num_steps) * c.env_slots.len() as u64)
        .sum()
}
