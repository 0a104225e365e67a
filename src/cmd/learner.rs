//! `headstart learner`: the learner role of a distributed run. Publishes version 0, then per
//! update: takes the rollout batch of the current version from the buffer server
//! (`NextRollout`), runs the PPO epochs, then `--bc-batches` BC steps on rows sampled from
//! the server's demos table, and publishes version v+1 (docs/ARCHITECTURE.md, "The cycle").
//! Optional BC pre-training (`--pretrain-steps`) runs before version 0 is published.
//!
//! With `--run-dir` every update appends its row to `metrics.jsonl`, then writes
//! `checkpoints/latest.safetensors` (the learner crate's checkpoint: weights, Adam, RNG,
//! counters, config; plus the published version), then publishes: the server never serves a
//! version the checkpoint is behind. A learner started on a run dir with a checkpoint
//! resumes from it (`--fresh`: starts over) and drops the rows written after it.
//!
//! A lost server (a failed call, or one that no longer serves this learner's version after a
//! restart) is reconnected with backoff; the learner then publishes its weights again as a
//! new version, above any the actors saw, so none waits for a version that never comes (in
//! sync mode an actor only collects on a version newer than its last rollout's, whose chunks
//! the restarted server, or a learner that died holding them, has lost).
//!
//! Prints one JSON line per event on stdout (`connected`, `resumed`, `pretrained`,
//! `published`, `republished`, `update`, `stopped`).

use std::future::Future;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use candle_core::Device;
use clap::Args;
use headstart_actor::client::{Client, connect};
use headstart_envs::minigrid::Task;
use headstart_envs::procgen::Game;
use headstart_learner::checkpoint::{read_checkpoint, truncate_metrics, write_replacing};
use headstart_learner::{BcConfig, DemoBatch, Learner, LearnerConfig, LearnerError, PpoConfig};
use headstart_policy::ModelSpec;
use headstart_proto::v1::{
    NextRolloutRequest, RolloutBatch, SampleDemosRequest, StatsReply, StatsRequest, WeightsChunk,
};
use serde_json::{Value, json};
use tokio_util::sync::CancellationToken;
use tonic::{Code, Status};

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
    /// Override the preset's discount (Table A: MiniGrid 0.99, Procgen 0.999).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// How long one NextRollout waits for missing actors before taking what is there.
    #[arg(long, default_value_t = 30_000)]
    pub rollout_timeout_ms: u32,
    /// Where `metrics.jsonl` and `checkpoints/latest.safetensors` go; a checkpoint found
    /// there is resumed from.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Start over even if `--run-dir` holds a checkpoint (it and `metrics.jsonl` are replaced).
    #[arg(long)]
    pub fresh: bool,
    /// Bearer token for the server's write calls.
    #[arg(long, env = "HEADSTART_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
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
fn pretrain_eval_settings(args: &LearnerArgs) -> anyhow::Result<Option<super::eval::PretrainEval>> {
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

fn collector(args: &LearnerArgs) -> anyhow::Result<Option<super::collect::Collector>> {
    super::collect::Collector::from_flags(
        &args.collect_thresholds,
        &args.collect_files,
        args.collect_provenance.as_deref(),
    )
}

/// Evaluates the pre-trained `learner` (on a blocking thread, from its parameters as
/// `version`), prints the `pretrain_eval` row and appends it to `metrics`.
async fn pretrain_eval(
    eval: super::eval::PretrainEval,
    learner: &Learner,
    version: u64,
    pretrain_steps: usize,
    metrics: Option<&mut std::fs::File>,
) -> anyhow::Result<()> {
    let policy = super::eval::learner_policy(learner, version)?;
    let row = tokio::task::spawn_blocking(move || eval.row(&policy, pretrain_steps))
        .await?
        .context("the BC-only evaluation after pre-training")?;
    if let Some(file) = metrics {
        writeln!(file, "{row}").context("writing metrics.jsonl")?;
        file.flush().context("writing metrics.jsonl")?;
    }
    print(&row);
    Ok(())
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
    };
    config.validate().map_err(|e| bad_input(e.to_string()))?;
    if args.bebold.is_some_and(|c| !(c.is_finite() && c >= 0.0)) {
        return Err(bad_input("--bebold: a finite weight >= 0"));
    }
    pretrain_eval_settings(args)?;
    collector(args)?;
    headstart_actor::client::endpoint_uri(&args.server).map_err(|e| bad_input(e.to_string()))?;
    Ok(config)
}

pub fn run(args: LearnerArgs) -> anyhow::Result<()> {
    let config = learner_config(&args)?;
    // The MiniGrid MLP's minibatches are small: one math thread is faster (bench train:
    // 12.3k vs 8.9k frames/s end to end). The Procgen IMPALA net keeps candle's default pool.
    if matches!(config.spec, ModelSpec::MinigridMlp { .. }) {
        super::default_to_one_math_thread();
    }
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

/// The learner's buffer server connection: every call that fails because the server went
/// away (or restarted) reconnects with backoff (100 ms doubling to 5 s) and is made again.
struct Link<'a> {
    args: &'a LearnerArgs,
    shutdown: CancellationToken,
    client: Client,
}

/// A call failed because the server is gone or going (a restart), not because it refused.
fn server_lost(status: &Status) -> bool {
    matches!(
        status.code(),
        Code::Unavailable
            | Code::Unknown
            | Code::Cancelled
            | Code::Aborted
            | Code::DeadlineExceeded
            | Code::Internal
    )
}

impl<'a> Link<'a> {
    /// Connects, retrying while the server is not up; None on shutdown.
    async fn connect(
        args: &'a LearnerArgs,
        shutdown: &CancellationToken,
    ) -> anyhow::Result<Option<Link<'a>>> {
        let mut delay = Duration::from_millis(100);
        loop {
            match connect(&args.server, args.token.as_deref()).await {
                Ok(client) => {
                    return Ok(Some(Link {
                        args,
                        shutdown: shutdown.clone(),
                        client,
                    }));
                }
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

    /// Makes `rpc` until it succeeds or the server refuses it; None on shutdown while the
    /// server is away.
    async fn call<T, Fut>(
        &mut self,
        what: &'static str,
        mut rpc: impl FnMut(Client) -> Fut,
    ) -> anyhow::Result<Option<T>>
    where
        Fut: Future<Output = Result<tonic::Response<T>, Status>>,
    {
        loop {
            match self.once(what, &mut rpc).await? {
                Some(reply) => return Ok(Some(reply)),
                None if self.reconnect().await? => {}
                None => return Ok(None),
            }
        }
    }

    /// Makes `rpc` once: its reply, or None when the server was lost (the caller reconnects).
    async fn once<T, Fut>(
        &mut self,
        what: &'static str,
        rpc: &mut impl FnMut(Client) -> Fut,
    ) -> anyhow::Result<Option<T>>
    where
        Fut: Future<Output = Result<tonic::Response<T>, Status>>,
    {
        match rpc(self.client.clone()).await {
            Ok(reply) => Ok(Some(reply.into_inner())),
            Err(status) if server_lost(&status) => {
                tracing::warn!(%status, call = what, "buffer server lost");
                Ok(None)
            }
            Err(status) => Err(anyhow::anyhow!("{what}: {status}")),
        }
    }

    /// A fresh connection after a lost call (the channel would reconnect by itself, but a
    /// fresh one also drops a broken HTTP/2 session); false on shutdown.
    async fn reconnect(&mut self) -> anyhow::Result<bool> {
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
            _ = self.shutdown.cancelled() => return Ok(false),
        }
        match Link::connect(self.args, &self.shutdown).await? {
            Some(fresh) => {
                self.client = fresh.client;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    async fn stats(&mut self) -> anyhow::Result<Option<StatsReply>> {
        self.call(
            "Stats",
            |mut c| async move { c.stats(StatsRequest {}).await },
        )
        .await
    }
}

/// The learner's weights as published: safetensors bytes and their sha256.
struct Blob {
    bytes: bytes::Bytes,
    sha256: String,
}

impl Blob {
    /// The weights as `version` (their header names it; after a resume or a lost server it
    /// is above the learner's update count, see the module doc).
    fn of(learner: &Learner, version: u64) -> anyhow::Result<Blob> {
        use sha2::Digest;
        let bytes = bytes::Bytes::from(headstart_policy::encode_weights(
            &learner.config().spec,
            version,
            &learner.params().tensor_map(),
        )?);
        let sha256 = hex::encode(sha2::Sha256::digest(&bytes));
        Ok(Blob { bytes, sha256 })
    }
}

/// Publishes the current weights as `version`; returns (served version, sha256 of the
/// safetensors bytes), None on shutdown while the server is away.
async fn publish(
    link: &mut Link<'_>,
    learner: &Learner,
    version: u64,
) -> anyhow::Result<Option<(u64, String)>> {
    publish_blob(link, learner, version, Blob::of(learner, version)?).await
}

async fn publish_blob(
    link: &mut Link<'_>,
    learner: &Learner,
    version: u64,
    Blob {
        bytes: blob,
        sha256,
    }: Blob,
) -> anyhow::Result<Option<(u64, String)>> {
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
    let ack = link
        .call("PublishWeights", |mut c| {
            let chunks = chunks.clone();
            async move { c.publish_weights(tokio_stream::iter(chunks)).await }
        })
        .await
        .with_context(|| format!("publishing weights version {version}"))?;
    Ok(ack.map(|ack| (ack.version, sha256)))
}

/// Largest SampleDemos reply the learner asks for: draws are grouped into calls up to this
/// size (MiniGrid: a whole update's 5 x 256 rows, or a pre-training group of 100, per call).
const SAMPLE_REPLY_BYTES: usize = 8 << 20;

/// `count` BC batches from the server's demos table; None when the table is empty (or on
/// shutdown while the server is away).
async fn fetch_demos(
    link: &mut Link<'_>,
    config: &LearnerConfig,
    first_step: u64,
    count: usize,
) -> anyhow::Result<Option<Prefetched>> {
    let (batch_size, obs_len) = (config.bc.batch_size, config.spec.obs_len());
    let per_call = (SAMPLE_REPLY_BYTES / (batch_size * (obs_len + 1)).max(1)).max(1);
    // One seed per BC step, from the run seed and the BC step count (checkpointed): the
    // draws are reproducible, across a resume too.
    let seeds: Vec<u64> = (0..count as u64)
        .map(|k| headstart_learner::bc::bc_sample_seed(config.seed, first_step + k))
        .collect();
    let mut batches = Vec::with_capacity(count);
    for group in seeds.chunks(per_call) {
        let request = SampleDemosRequest {
            batch_size: batch_size as u32,
            seeds: group.to_vec(),
            ..Default::default()
        };
        let reply = link
            .call("SampleDemos", |mut c| {
                let request = request.clone();
                async move {
                    match c.sample_demos(request).await {
                        // An empty table is an answer, not a failure.
                        Err(status) if status.code() == Code::FailedPrecondition => {
                            Ok(tonic::Response::new(None))
                        }
                        other => other.map(|r| r.map(Some)),
                    }
                }
            })
            .await?;
        let Some(Some(reply)) = reply else {
            return Ok(None);
        };
        if reply.actions.len() != group.len() * batch_size
            || reply.observations.len() != reply.actions.len() * obs_len
        {
            anyhow::bail!(
                "SampleDemos answered {} rows ({} observation bytes) for {} draws of {batch_size} rows of {obs_len} bytes",
                reply.actions.len(),
                reply.observations.len(),
                group.len()
            );
        }
        for (obs, actions) in reply
            .observations
            .chunks(batch_size * obs_len)
            .zip(reply.actions.chunks(batch_size))
        {
            batches.push(DemoBatch {
                obs: obs.to_vec(),
                actions: actions.to_vec(),
            });
        }
    }
    Ok(Some(Prefetched::new(obs_len, batches)))
}

/// Runs `steps` BC steps on fetched rows (in groups, so memory stays small); returns the
/// mean loss, or None when the demos table is empty.
async fn bc_phase(
    link: &mut Link<'_>,
    mut learner: Learner,
    steps: usize,
) -> anyhow::Result<(Learner, Option<f64>)> {
    let mut total = 0.0;
    let mut done = 0;
    while done < steps {
        let group = (steps - done).min(100);
        let first = learner.counters().bc_steps;
        let Some(mut demos) = fetch_demos(link, learner.config(), first, group).await? else {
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

/// Where the learner's state goes: `<run-dir>/checkpoints/latest.safetensors`.
///
/// A checkpoint is written after every update (before its version is published), and
/// fsynced when the last fsynced one is [`CHECKPOINT_FSYNC_EVERY`] old, and at the end: an
/// fsync per update cost 1-3 ms of the learner's ~35 ms O1Dlhb update, on its critical
/// path. Every checkpoint survives a crash of the learner process (the kernel holds what
/// was written); an OS crash or power loss rolls back at most that long.
struct Checkpoints {
    path: PathBuf,
    last_fsync: std::cell::Cell<Option<Instant>>,
}

/// How old the last fsynced checkpoint may get.
const CHECKPOINT_FSYNC_EVERY: std::time::Duration = std::time::Duration::from_secs(10);

/// What the service learner keeps beside the learner crate's state in a checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
struct Saved {
    role: String,
    /// The version published with these weights.
    version: u64,
    /// Seconds of training before this checkpoint, over all of the run's learner processes.
    wall_s: f64,
}

impl Checkpoints {
    fn new(path: PathBuf) -> Self {
        Self {
            path,
            last_fsync: std::cell::Cell::new(None),
        }
    }

    /// Writes the checkpoint; `fsync` forces it to disk now (else it is when due).
    fn save(
        &self,
        learner: &Learner,
        version: u64,
        wall_s: f64,
        fsync: bool,
    ) -> anyhow::Result<()> {
        let saved = Saved {
            role: "learner".into(),
            version,
            wall_s,
        };
        let bytes = learner.checkpoint_bytes(&serde_json::to_value(saved)?)?;
        let fsync = fsync
            || self
                .last_fsync
                .get()
                .is_none_or(|at| at.elapsed() >= CHECKPOINT_FSYNC_EVERY);
        write_replacing(&self.path, &bytes, fsync)
            .with_context(|| format!("writing checkpoint {}", self.path.display()))?;
        if fsync {
            self.last_fsync.set(Some(Instant::now()));
        }
        Ok(())
    }

    /// The checkpoint's learner and what was saved with it; a checkpoint of other arguments
    /// or another role is bad input.
    fn load(&self, config: &LearnerConfig) -> anyhow::Result<(Learner, Saved)> {
        let place = self.path.display();
        let (learner, extra) = read_checkpoint(&self.path, &Device::Cpu).map_err(|e| match e {
            LearnerError::Checkpoint { .. } | LearnerError::Config { .. } => {
                bad_input(format!("{e} (--fresh starts over)"))
            }
            other => anyhow::Error::new(other).context(format!("reading checkpoint {place}")),
        })?;
        let saved: Saved = serde_json::from_value(extra)
            .ok()
            .filter(|s: &Saved| s.role == "learner")
            .ok_or_else(|| {
                bad_input(format!(
                    "checkpoint {place} is not a learner role's (--fresh starts over)"
                ))
            })?;
        if learner.config() != config {
            return Err(bad_input(format!(
                "checkpoint {place} was written with other arguments (saved {:?}, given {config:?}; --fresh starts over)",
                learner.config()
            )));
        }
        Ok((learner, saved))
    }
}

/// The first version of this process: above the checkpoint's (a resumed learner's weights
/// go out as a new version, see the module doc) and above whatever the server serves.
fn first_version(resumed: Option<u64>, stats: &StatsReply) -> u64 {
    let after_checkpoint = resumed.map_or(0, |v| v + 1);
    if stats.weights_served {
        after_checkpoint.max(stats.weights_version + 1)
    } else {
        after_checkpoint
    }
}

/// Progress that lives beside the learner: the version it serves and the training time.
struct Run {
    version: u64,
    wall_before: f64,
    started: Instant,
    checkpoints: Option<Checkpoints>,
}

impl Run {
    fn wall_s(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// The checkpoint after an update (fsynced when due).
    fn checkpoint(&self, learner: &Learner) -> anyhow::Result<()> {
        self.save(learner, false)
    }

    /// The checkpoint a stop leaves behind, on disk.
    fn final_checkpoint(&self, learner: &Learner) -> anyhow::Result<()> {
        self.save(learner, true)
    }

    fn save(&self, learner: &Learner, fsync: bool) -> anyhow::Result<()> {
        match &self.checkpoints {
            Some(c) => c.save(learner, self.version, self.wall_s(), fsync),
            None => Ok(()),
        }
    }
}

/// Before waiting for rollouts of `run.version`: if the server does not serve it (it
/// restarted, or a publish was lost with it), checkpoint and publish the weights again as a
/// new version. None on shutdown.
async fn ensure_served(
    link: &mut Link<'_>,
    learner: &Learner,
    run: &mut Run,
) -> anyhow::Result<Option<()>> {
    loop {
        let Some(stats) = link.stats().await? else {
            return Ok(None);
        };
        if stats.weights_served && stats.weights_version == run.version {
            return Ok(Some(()));
        }
        let lost = run.version;
        run.version = first_version(Some(run.version), &stats);
        tracing::warn!(
            lost,
            served = stats.weights_served.then_some(stats.weights_version),
            version = run.version,
            "the server does not serve this learner's version; publishing it again"
        );
        run.checkpoint(learner)?;
        let Some((version, sha256)) = publish(link, learner, run.version).await? else {
            return Ok(None);
        };
        print(&json!({
            "event": "republished",
            "version": version,
            "lost": lost,
            "weights_sha256": sha256,
        }));
    }
}

/// Opens `metrics.jsonl`: appended to after the rows past `resumed_updates` are dropped,
/// or created empty.
fn open_metrics(dir: &Path, resumed_updates: Option<u64>) -> anyhow::Result<std::fs::File> {
    let path = dir.join("metrics.jsonl");
    let opened = match resumed_updates {
        Some(updates) => {
            truncate_metrics(&path, "update", updates)
                .with_context(|| format!("dropping rows past update {updates}"))?;
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
        }
        None => std::fs::File::create(&path),
    };
    opened.with_context(|| format!("opening {}", path.display()))
}

async fn serve(args: LearnerArgs, config: LearnerConfig) -> anyhow::Result<()> {
    let shutdown = CancellationToken::new();
    tokio::spawn(super::actor::cancel_on_signal(shutdown.clone()));
    let checkpoints = match &args.run_dir {
        Some(dir) => {
            let folder = dir.join("checkpoints");
            std::fs::create_dir_all(&folder)
                .with_context(|| format!("creating {}", folder.display()))?;
            Some(Checkpoints::new(folder.join("latest.safetensors")))
        }
        None => None,
    };
    let resumed = match &checkpoints {
        Some(c) if c.path.exists() && args.fresh => {
            // Gone now, not at the first update: a restart before that must not resume it.
            std::fs::remove_file(&c.path)
                .with_context(|| format!("removing {}", c.path.display()))?;
            None
        }
        Some(c) if c.path.exists() => Some(c.load(&config)?),
        _ => None,
    };
    let mut metrics = match &args.run_dir {
        Some(dir) => Some(open_metrics(
            dir,
            resumed.as_ref().map(|(l, _)| l.counters().updates),
        )?),
        None => None,
    };
    let mut collector = collector(&args)?;
    let mut bebold = args.bebold.map(headstart_learner::bebold::BeBold::new);
    if let (Some(collector), Some(dir), Some(_)) = (collector.as_mut(), &args.run_dir, &resumed) {
        collector.skip_reached(&dir.join("metrics.jsonl"))?;
    }
    let Some(mut link) = Link::connect(&args, &shutdown).await? else {
        return Ok(());
    };
    print(&json!({"event": "connected", "server": args.server}));
    let Some(stats) = link.stats().await? else {
        return Ok(());
    };
    let (mut learner, mut run) = match resumed {
        Some((learner, saved)) => {
            let counters = learner.counters();
            let run = Run {
                version: first_version(Some(saved.version), &stats),
                wall_before: saved.wall_s,
                started: Instant::now(),
                checkpoints,
            };
            tracing::info!(
                checkpoint_version = saved.version,
                version = run.version,
                updates = counters.updates,
                frames = counters.frames,
                "resuming from the checkpoint"
            );
            print(&json!({
                "event": "resumed",
                "version": run.version,
                "checkpoint_version": saved.version,
                "update": counters.updates,
                "frames": counters.frames,
                "bc_steps": counters.bc_steps,
            }));
            (learner, run)
        }
        None => {
            let mut learner = Learner::new(config.clone(), &Device::Cpu)?;
            let run = Run {
                version: first_version(None, &stats),
                wall_before: 0.0,
                started: Instant::now(),
                checkpoints,
            };
            if args.pretrain_steps > 0 {
                let (back, loss) = tokio::select! {
                    pretrained = bc_phase(&mut link, learner, args.pretrain_steps) => pretrained?,
                    // Pre-training takes thousands of steps: a stop request must not wait for them.
                    _ = shutdown.cancelled() => return Ok(()),
                };
                learner = back;
                let Some(loss) = loss else {
                    anyhow::bail!(
                        "--pretrain-steps needs demonstrations, the server's demos table is empty"
                    );
                };
                print(
                    &json!({"event": "pretrained", "steps": args.pretrain_steps, "bc_loss": loss}),
                );
                if let Some(eval) = pretrain_eval_settings(&args)? {
                    let steps = args.pretrain_steps;
                    let evaluated =
                        pretrain_eval(eval, &learner, run.version, steps, metrics.as_mut());
                    tokio::select! {
                        done = evaluated => done?,
                        _ = shutdown.cancelled() => return Ok(()),
                    }
                }
            }
            (learner, run)
        }
    };
    run.checkpoint(&learner)?;
    let Some((version, sha256)) = publish(&mut link, &learner, run.version).await? else {
        return Ok(());
    };
    print(&json!({"event": "published", "version": version, "weights_sha256": sha256}));
    // The version the server last acknowledged publishing, until the loop checks it.
    let mut confirmed = Some(version);
    loop {
        let counters = learner.counters();
        if args.updates.is_some_and(|n| counters.updates >= n) || counters.frames >= args.max_frames
        {
            break;
        }
        // Where an update's wall time goes, reported per row (`phase_ms`).
        let waiting_since = std::time::Instant::now();
        // Right after the server acknowledged publishing this version, it serves it: the
        // check (a Stats call) is for every other way into this point (a first or a lost
        // publish, a reconnect, a rollout timeout).
        if confirmed.take() != Some(run.version) {
            let served = tokio::select! {
                served = ensure_served(&mut link, &learner, &mut run) => served?,
                _ = shutdown.cancelled() => break,
            };
            if served.is_none() {
                break;
            }
        }
        tracing::debug!(version = run.version, "weights served");
        let request = NextRolloutRequest {
            version: run.version,
            steps: args.steps_per_update as u32,
            timeout_ms: args.rollout_timeout_ms,
        };
        let mut next_rollout = |mut c: Client| async move { c.next_rollout(request).await };
        let batch = tokio::select! {
            reply = link.once("NextRollout", &mut next_rollout) => reply?,
            _ = shutdown.cancelled() => break,
        };
        let Some(batch) = batch else {
            // Not made again as it is: a restarted server has lost this version's weights
            // and rollouts, which ensure_served, at the top of the loop, sees to.
            if !link.reconnect().await? {
                break;
            }
            continue;
        };
        if batch.chunks.is_empty() {
            tracing::warn!(
                version = run.version,
                "no rollouts arrived before the timeout; waiting again"
            );
            continue;
        }
        let rollout_wait = waiting_since.elapsed();
        tracing::debug!(version = run.version, "rollout batch received");
        let ppo_since = std::time::Instant::now();
        let mut rollout = rollout_from_batch(&batch, config.spec.obs_len())?;
        let intrinsic_mean = bebold.as_mut().map(|b| b.shape(&mut rollout));
        let first_bc_step = learner.counters().bc_steps;
        let ppo = tokio::task::spawn_blocking(move || {
            let stats = learner.ppo_update(&rollout);
            (learner, stats)
        });
        // This update's BC rows depend only on the BC steps' seeds and on the demos table as
        // this version's commit left it (done before NextRollout answered), not on the PPO
        // result: they are fetched while PPO runs, and so are the server's stats for this
        // update's row (in sync mode nothing reaches the server until the next version).
        let prefetch = async {
            let demos = if args.bc_batches == 0 {
                None
            } else {
                fetch_demos(&mut link, &config, first_bc_step, args.bc_batches).await?
            };
            anyhow::Ok((demos, link.stats().await?))
        };
        let (ppo, prefetched) = tokio::join!(ppo, prefetch);
        let (back, stats) = ppo?;
        learner = back;
        let stats = stats?;
        let (demos, server) = prefetched?;
        let Some(server) = server else {
            return Ok(());
        };
        let ppo_time = ppo_since.elapsed();
        let bc_since = std::time::Instant::now();
        let (back, bc_loss) = match demos {
            Some(mut demos) => {
                let steps = args.bc_batches;
                let (back, loss) = tokio::task::spawn_blocking(move || {
                    let loss = learner.bc_steps(&mut demos, steps);
                    (learner, loss)
                })
                .await?;
                (back, Some(loss?))
            }
            None => (learner, None),
        };
        learner = back;
        let bc_time = bc_since.elapsed();
        let trained_on = run.version;
        run.version += 1;
        let blob = Blob::of(&learner, run.version)?;
        let after = learner.counters();
        let lags: Vec<u64> = batch
            .chunks
            .iter()
            .map(|c| trained_on.saturating_sub(c.policy_version))
            .collect();
        let mut row = json!({
            "event": "update",
            "update": after.updates,
            "policy_version": trained_on,
            "published": run.version,
            "frames": after.frames,
            "chunks": batch.chunks.len(),
            "steps": rollout_steps(&batch),
            "timed_out": batch.timed_out,
            "dropped_stale": batch.dropped_stale,
            "policy_lag_min": lags.iter().min(),
            "policy_lag_avg": lags.iter().sum::<u64>() as f64 / lags.len() as f64,
            "policy_lag_max": lags.iter().max(),
            "policy_loss": stats.policy_loss,
            "value_loss": stats.value_loss,
            "entropy": stats.entropy,
            "approx_kl": stats.approx_kl,
            "clipfrac": stats.clipfrac,
            "explained_variance": headstart_learner::metrics::finite(stats.explained_variance),
            "bc_loss": bc_loss,
            "bc_steps": after.bc_steps,
            "intrinsic_mean": intrinsic_mean,
            // A full window's mean, null until 100 training episodes have finished.
            "return_mean100": server.return_mean100,
            "episodes_in_window": server.episodes_in_window,
            "episodes_total": server.episodes_total,
            "demos_rows": server.demo_rows,
            "actors_alive": server.actors_alive,
            "server_frames": server.frames,
            "wall_s": run.wall_s(),
            "weights_sha256": &blob.sha256,
            // Waiting for this version's rollouts (actors stepping, transport), the PPO
            // epochs (the BC rows' SampleDemos and the Stats call run meanwhile), the BC steps;
            // checkpoint and publish follow.
            "phase_ms": {
                "rollout_wait": rollout_wait.as_secs_f64() * 1e3,
                "ppo": ppo_time.as_secs_f64() * 1e3,
                "bc": bc_time.as_secs_f64() * 1e3,
            },
        });
        if let Some(evaluation) = &server.latest_evaluation {
            row["test_return"] = evaluation.mean_return.into();
            row["test_success"] = evaluation.success_rate.into();
            row["test_policy_version"] = evaluation.policy_version.into();
        }
        // A collection's exports come first: the table is as this update's BC sampled it
        // (the next commit waits for the next NextRollout), and a crash before the row
        // makes the resumed learner export again.
        let collected = match collector.as_mut() {
            Some(collector) => collector.export_due(&mut link.client, &row).await?,
            None => Vec::new(),
        };
        // Row, then checkpoint, then publish: a crash between any two leaves a checkpoint
        // that the rows past it are dropped against, and no served version ahead of it.
        if let Some(file) = metrics.as_mut() {
            writeln!(file, "{row}").context("writing metrics.jsonl")?;
            file.flush().context("writing metrics.jsonl")?;
        }
        run.checkpoint(&learner)?;
        let Some((acknowledged, _)) = publish_blob(&mut link, &learner, run.version, blob).await?
        else {
            return Ok(());
        };
        confirmed = Some(acknowledged);
        print(&row);
        for event in &collected {
            print(event);
        }
    }
    // A stop between updates: the state is the last checkpoint's, with the time trained.
    run.final_checkpoint(&learner)?;
    let counters = learner.counters();
    print(&json!({
        "event": "stopped",
        "updates": counters.updates,
        "frames": counters.frames,
        "bc_steps": counters.bc_steps,
        "version": run.version,
    }));
    Ok(())
}

fn rollout_steps(batch: &RolloutBatch) -> u64 {
    batch
        .chunks
        .iter()
        .map(|c| u64::from(c.num_steps) * c.env_slots.len() as u64)
        .sum()
}
