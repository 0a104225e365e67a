//! The simulated clients of a soak run, each on its own gRPC connection as the real roles
//! are: actors (WatchWeights, then per rollout SubmitEpisodes of the episodes that finished
//! in it and SubmitRollouts of the chunk, a Heartbeat a second), demo submitters
//! (SubmitDemos streams), and one learner (NextRollout, SampleDemos for its BC steps,
//! PublishWeights of a new version per update). Each counts what was acknowledged.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use bytes::Bytes;
use headstart_buffer_server::client::Client;
use headstart_proto::v1::{
    Episode, EpisodeBatch, Heartbeat, NextRolloutRequest, RolloutChunk, SampleDemosRequest,
    WatchWeightsRequest, Weights,
};
use headstart_proto::weights::{Reassembler, to_chunks};

/// Acknowledged work, counted by the clients.
#[derive(Default)]
pub struct Tally {
    pub online_calls: AtomicU64,
    pub online_episodes: AtomicU64,
    pub online_rows: AtomicU64,
    pub chunks: AtomicU64,
    pub chunk_rows: AtomicU64,
    pub demo_calls: AtomicU64,
    pub demo_episodes: AtomicU64,
    pub demo_rows: AtomicU64,
    pub updates: AtomicU64,
    pub chunks_taken: AtomicU64,
    pub rows_taken: AtomicU64,
    pub dropped_stale: AtomicU64,
    pub sampled_rows: AtomicU64,
    pub heartbeats: AtomicU64,
    pub weights_deliveries: AtomicU64,
    pub weights_bytes_delivered: AtomicU64,
    /// Replies whose `accepted` differs from what the call sent.
    pub ack_mismatches: AtomicU64,
    pub errors: Mutex<HashMap<&'static str, u64>>,
}

impl Tally {
    fn error(&self, rpc: &'static str, status: &tonic::Status) {
        tracing::warn!(rpc, %status, "soak call failed");
        *self
            .errors
            .lock()
            .expect("errors lock")
            .entry(rpc)
            .or_default() += 1;
    }

    fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }
}

/// Call durations (seconds) per RPC.
#[derive(Default)]
pub struct Latencies {
    pub submit_episodes: Mutex<Vec<f64>>,
    pub submit_rollouts: Mutex<Vec<f64>>,
    pub submit_demos: Mutex<Vec<f64>>,
    pub sample_demos: Mutex<Vec<f64>>,
    pub next_rollout: Mutex<Vec<f64>>,
    pub publish_weights: Mutex<Vec<f64>>,
    /// From the start of a PublishWeights call to a watcher holding the whole version.
    pub weights_delivery: Mutex<Vec<f64>>,
}

fn record(into: &Mutex<Vec<f64>>, since: Instant) {
    into.lock()
        .expect("latency lock")
        .push(since.elapsed().as_secs_f64());
}

/// Everything the clients share.
pub struct Ctx {
    pub deadline: Instant,
    /// Finished episodes the actors cycle through (online) and the submitters send (demos).
    pub episodes: Vec<Episode>,
    pub demos: Vec<Episode>,
    pub envs: usize,
    pub steps: usize,
    /// Per actor; 0: as fast as the server takes them.
    pub actor_steps_per_s: f64,
    pub demo_episodes_per_call: usize,
    pub demo_interval: Duration,
    pub learner_steps: usize,
    pub bc_batch: usize,
    pub bc_batches: usize,
    /// One version's safetensors per update (`encode_weights` puts the version in the
    /// header, so each differs a little; the size is the architecture's).
    pub weights: Box<dyn Fn(u64) -> Weights + Send + Sync>,
    pub tally: Tally,
    pub latency: Latencies,
    /// When each version's PublishWeights started.
    pub published: Mutex<HashMap<u64, Instant>>,
}

impl Ctx {
    fn running(&self) -> bool {
        Instant::now() < self.deadline
    }

    /// The chunk an actor sends every rollout (its bytes shared, only the tags change):
    /// `envs x steps` observations taken from the online episodes in turn.
    pub fn chunk_template(&self, actor: u32) -> anyhow::Result<RolloutChunk> {
        let n = self.envs * self.steps;
        let first = &self.episodes[0];
        let obs_len = first.observations.len() / first.actions.len();
        let mut observations = Vec::with_capacity(n * obs_len);
        let mut actions = Vec::with_capacity(n);
        let mut level_seeds = Vec::with_capacity(n);
        for episode in self.episodes.iter().cycle().skip(actor as usize) {
            let take = (n - actions.len()).min(episode.actions.len());
            observations.extend_from_slice(&episode.observations[..take * obs_len]);
            actions.extend_from_slice(&episode.actions[..take]);
            level_seeds.extend(std::iter::repeat_n(episode.level_seed, take));
            if actions.len() == n {
                break;
            }
        }
        let slots = u32::try_from(self.envs).context("--envs")?;
        Ok(RolloutChunk {
            actor_id: actor,
            env_slots: (actor * slots..(actor + 1) * slots).collect(),
            num_steps: u32::try_from(self.steps).context("--steps")?,
            env_id: first.env_id.clone(),
            obs_spec: first.obs_spec.clone(),
            observations: Bytes::from(observations),
            actions: Bytes::from(actions),
            log_probs: vec![-1.9; n],
            values: vec![0.0; n],
            rewards: vec![0.0; n],
            dones: vec![false; n],
            truncated: vec![false; n],
            truncation_values: vec![0.0; n],
            level_seeds,
            bootstrap_values: vec![0.0; self.envs],
            ..RolloutChunk::default()
        })
    }
}

/// One simulated actor until the deadline.
pub async fn actor(ctx: Arc<Ctx>, id: u32, mut client: Client) -> anyhow::Result<()> {
    let version = Arc::new(AtomicU64::new(0));
    let watching = tokio::spawn(watch(
        Arc::clone(&ctx),
        client.clone(),
        Arc::clone(&version),
    ));
    let template = ctx.chunk_template(id)?;
    let chunk_rows = (ctx.envs * ctx.steps) as u64;
    let start = Instant::now();
    let mut next = (id as usize * 7) % ctx.episodes.len();
    let (mut sequence, mut frames) = (0u64, 0u64);
    let mut last_heartbeat: Option<Instant> = None;
    while ctx.running() {
        // The episodes that finished during this rollout: about as many rows as the chunk.
        let mut batch = Vec::new();
        let mut rows = 0;
        while rows < chunk_rows {
            let mut episode = ctx.episodes[next].clone();
            next = (next + 1) % ctx.episodes.len();
            rows += episode.actions.len() as u64;
            episode.actor_id = id;
            episode.policy_version = version.load(Ordering::Relaxed);
            batch.push(episode);
        }
        let count = batch.len() as u64;
        let t = Instant::now();
        match client
            .submit_episodes(EpisodeBatch { episodes: batch })
            .await
        {
            Ok(ack) => {
                record(&ctx.latency.submit_episodes, t);
                acknowledged(&ctx.tally, count, ack.into_inner().accepted);
                Tally::add(&ctx.tally.online_calls, 1);
                Tally::add(&ctx.tally.online_episodes, count);
                Tally::add(&ctx.tally.online_rows, rows);
            }
            Err(status) => ctx.tally.error("SubmitEpisodes", &status),
        }
        let chunk = RolloutChunk {
            sequence,
            policy_version: version.load(Ordering::Relaxed),
            ..template.clone()
        };
        let t = Instant::now();
        match client.submit_rollouts(chunk).await {
            Ok(ack) => {
                record(&ctx.latency.submit_rollouts, t);
                acknowledged(&ctx.tally, 1, ack.into_inner().accepted);
                Tally::add(&ctx.tally.chunks, 1);
                Tally::add(&ctx.tally.chunk_rows, chunk_rows);
                sequence += 1;
                frames += chunk_rows;
            }
            Err(status) => ctx.tally.error("SubmitRollouts", &status),
        }
        if last_heartbeat.is_none_or(|at| at.elapsed() >= Duration::from_secs(1)) {
            let beat = Heartbeat {
                actor_id: id,
                frames,
                policy_version: version.load(Ordering::Relaxed),
                uplink_session: 0,
            };
            match client.heartbeat(beat).await {
                Ok(_) => Tally::add(&ctx.tally.heartbeats, 1),
                Err(status) => ctx.tally.error("Heartbeat", &status),
            }
            last_heartbeat = Some(Instant::now());
        }
        if ctx.actor_steps_per_s > 0.0 {
            // Paced like an actor whose envs make `actor_steps_per_s` frames a second.
            let due = start + Duration::from_secs_f64(frames as f64 / ctx.actor_steps_per_s);
            tokio::time::sleep_until(due.min(ctx.deadline).into()).await;
        }
    }
    watching.abort();
    Ok(())
}

fn acknowledged(tally: &Tally, sent: u64, accepted: u64) {
    if accepted != sent {
        Tally::add(&tally.ack_mismatches, 1);
    }
}

/// Follows WatchWeights, as an actor does, noting each whole version's arrival.
async fn watch(ctx: Arc<Ctx>, mut client: Client, version: Arc<AtomicU64>) {
    let request = WatchWeightsRequest {
        after_version: 0,
        shm_subscriber: String::new(),
    };
    let mut stream = match client.watch_weights(request).await {
        Ok(reply) => reply.into_inner(),
        Err(status) => return ctx.tally.error("WatchWeights", &status),
    };
    let mut joining = Reassembler::stream();
    loop {
        let chunk = match stream.message().await {
            Ok(Some(chunk)) => chunk,
            Ok(None) => return,
            Err(status) => {
                if ctx.running() {
                    ctx.tally.error("WatchWeights", &status);
                }
                return;
            }
        };
        match joining.push(chunk) {
            Ok(Some(weights)) => {
                version.store(weights.version, Ordering::Relaxed);
                Tally::add(&ctx.tally.weights_deliveries, 1);
                Tally::add(
                    &ctx.tally.weights_bytes_delivered,
                    weights.safetensors.len() as u64,
                );
                let started = ctx
                    .published
                    .lock()
                    .expect("published lock")
                    .get(&weights.version)
                    .copied();
                if let Some(started) = started {
                    record(&ctx.latency.weights_delivery, started);
                }
            }
            Ok(None) => {}
            Err(error) => {
                tracing::warn!(%error, "soak watcher got a bad weights stream");
                *ctx.tally
                    .errors
                    .lock()
                    .expect("errors lock")
                    .entry("WatchWeights")
                    .or_default() += 1;
                return;
            }
        }
    }
}

/// One demo submitter until the deadline: `demo_episodes_per_call` demos per SubmitDemos
/// stream, then a pause of `demo_interval`.
pub async fn submitter(ctx: Arc<Ctx>, id: usize, mut client: Client) -> anyhow::Result<()> {
    let per_call = ctx.demo_episodes_per_call;
    let mut next = (id * per_call) % ctx.demos.len();
    while ctx.running() {
        let batch: Vec<Episode> = (0..per_call)
            .map(|i| ctx.demos[(next + i) % ctx.demos.len()].clone())
            .collect();
        next = (next + per_call) % ctx.demos.len();
        let rows: u64 = batch.iter().map(|e| e.actions.len() as u64).sum();
        let t = Instant::now();
        match client.submit_demos(tokio_stream::iter(batch)).await {
            Ok(ack) => {
                record(&ctx.latency.submit_demos, t);
                acknowledged(&ctx.tally, per_call as u64, ack.into_inner().accepted);
                Tally::add(&ctx.tally.demo_calls, 1);
                Tally::add(&ctx.tally.demo_episodes, per_call as u64);
                Tally::add(&ctx.tally.demo_rows, rows);
            }
            Err(status) => ctx.tally.error("SubmitDemos", &status),
        }
        tokio::time::sleep_until(
            (Instant::now() + ctx.demo_interval)
                .min(ctx.deadline)
                .into(),
        )
        .await;
    }
    Ok(())
}

/// The learner until the deadline: per update NextRollout of `learner_steps`, one
/// SampleDemos of `bc_batches x bc_batch` rows, PublishWeights of the next version. It does
/// no arithmetic, so it asks as fast as the server answers.
pub async fn learner(ctx: Arc<Ctx>, mut client: Client) -> anyhow::Result<()> {
    let mut version = 0u64;
    publish(&ctx, &mut client, version).await?;
    let mut seed = 0u64;
    while ctx.running() {
        let request = NextRolloutRequest {
            version,
            steps: u32::try_from(ctx.learner_steps).context("--learner-steps")?,
            timeout_ms: 1000,
            // Async: a timeout hands over whatever arrived, as a real async learner takes it.
            require_full: false,
        };
        let t = Instant::now();
        let batch = match client.next_rollout(request).await {
            Ok(reply) => reply.into_inner(),
            Err(status) => {
                ctx.tally.error("NextRollout", &status);
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        record(&ctx.latency.next_rollout, t);
        let rows: u64 = batch
            .chunks
            .iter()
            .map(|c| u64::from(c.num_steps) * c.env_slots.len() as u64)
            .sum();
        Tally::add(&ctx.tally.chunks_taken, batch.chunks.len() as u64);
        Tally::add(&ctx.tally.rows_taken, rows);
        Tally::add(&ctx.tally.dropped_stale, batch.dropped_stale);
        if batch.chunks.is_empty() {
            continue;
        }
        let request = SampleDemosRequest {
            batch_size: u32::try_from(ctx.bc_batch).context("--bc-batch")?,
            seed: 0,
            seeds: (0..ctx.bc_batches as u64).map(|b| seed + b).collect(),
        };
        seed += ctx.bc_batches as u64;
        let t = Instant::now();
        match client.sample_demos(request).await {
            Ok(reply) => {
                record(&ctx.latency.sample_demos, t);
                Tally::add(
                    &ctx.tally.sampled_rows,
                    reply.into_inner().actions.len() as u64,
                );
            }
            Err(status) => ctx.tally.error("SampleDemos", &status),
        }
        version += 1;
        publish(&ctx, &mut client, version).await?;
        Tally::add(&ctx.tally.updates, 1);
    }
    Ok(())
}

async fn publish(ctx: &Ctx, client: &mut Client, version: u64) -> anyhow::Result<()> {
    let chunks = to_chunks(&(ctx.weights)(version));
    let t = Instant::now();
    ctx.published
        .lock()
        .expect("published lock")
        .insert(version, t);
    client
        .publish_weights(tokio_stream::iter(chunks))
        .await
        .with_context(|| format!("PublishWeights of version {version}"))?;
    record(&ctx.latency.publish_weights, t);
    Ok(())
}
