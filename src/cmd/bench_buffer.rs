//! `headstart bench buffer`: the buffer server's hot paths, one JSON line each.
//!
//! - `ranking`: a full demos table (default 10,000 rows) takes each PPO update's finished
//!   episodes (about `--steps-per-update` steps, the paper's 2048) with exact incremental
//!   rescoring, then `--bc-batches` x `--bc-batch` uniform samples. Compare with
//!   `benches/buffer_sort_and_drop.py` (the paper's per-update re-sort, numpy) on the same file.
//! - `ingest`: an in-process server; `--actors` clients each submit `--calls` batches of
//!   `--episodes-per-call` episodes over gRPC (SubmitEpisodes) or shm (BulkMessage), and
//!   the clock stops when the server has applied them all (fsynced to its log).
//!
//! - `soak` and `broadcast`: load on a real `headstart buffer-server` process
//!   ([`super::bench_soak`]).
//! - `buffer1ep`: the memory of the paper's Buffer_1ep table on Procgen episodes
//!   ([`super::bench_buffer1ep`]).
//!
//! Episodes come from a demo dataset (`demos generate ...`), cycled as needed.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, ValueEnum};
use headstart_buffer_server::config::{DemosConfig, ServerConfig};
use headstart_buffer_server::demos::dataset::{demo_message, episode_header};
use headstart_buffer_server::demos::{DemoTable, Origin};
use headstart_buffer_server::server::{self, ServerOptions};
use headstart_proto::dataset::DatasetReader;
use headstart_proto::v1::{BulkMessage, Episode, EpisodeBatch, EpisodeSource, bulk_message};
use headstart_transport::{Address, AnyPublisher, Publisher};
use prost::Message;
use serde_json::json;
use tokio_util::sync::CancellationToken;

use super::{bad_input, progress};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Phase {
    Ranking,
    Ingest,
    /// Actors, demo submitters and a learner against a buffer-server process for a while.
    Soak,
    /// One weights version to N WatchWeights subscribers, version after version.
    Broadcast,
    /// Buffer_1ep's table (one episode per level, no row cap) on random-policy Procgen
    /// episodes: what it holds in memory.
    Buffer1ep,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Via {
    Grpc,
    Shm,
}

#[derive(Args)]
pub struct BufferBenchArgs {
    /// What to measure.
    #[arg(long, value_enum, default_value_t = Phase::Ranking)]
    pub phase: Phase,
    /// Demo dataset the episodes come from (every phase but broadcast).
    #[arg(long)]
    pub episodes: Option<PathBuf>,
    /// Demos table capacity in rows.
    #[arg(long, default_value_t = 10_000)]
    pub capacity: usize,
    /// Ranking: PPO updates to time (after the table is full).
    #[arg(long, default_value_t = 200)]
    pub updates: usize,
    /// Ranking: steps of finished episodes inserted per update.
    #[arg(long, default_value_t = 2048)]
    pub steps_per_update: usize,
    #[arg(long, default_value_t = 5)]
    pub bc_batches: usize,
    #[arg(long, default_value_t = 256)]
    pub bc_batch: usize,
    /// Ingest: transport.
    #[arg(long, value_enum, default_value_t = Via::Grpc)]
    pub via: Via,
    /// Ingest: concurrent clients; soak: simulated actors; broadcast: subscribers.
    #[arg(long, default_value_t = 64)]
    pub actors: usize,
    /// Ingest: calls per client.
    #[arg(long, default_value_t = 20)]
    pub calls: usize,
    /// Ingest: episodes per call.
    #[arg(long, default_value_t = 4)]
    pub episodes_per_call: usize,
    /// Buffer1ep: the Procgen game.
    #[arg(long, default_value = "procgen:ninja")]
    pub task: String,
    /// Buffer1ep: training levels (the paper: 200).
    #[arg(long, default_value_t = 200)]
    pub levels: u32,
    /// Buffer1ep: frames of the random policy (16 envs).
    #[arg(long, default_value_t = 200_000)]
    pub frames: u64,
    /// Buffer1ep: the table's `demos.obs_memory_budget_mb`.
    #[arg(long, default_value_t = headstart_buffer_server::config::DEFAULT_OBS_MEMORY_BUDGET_MB)]
    pub obs_budget_mb: u64,
    #[command(flatten)]
    pub soak: super::bench_soak::SoakArgs,
}

/// The dataset's episodes as SubmitDemos sends them (level generator, action order and
/// source from the file's metadata, so the server can replay them).
fn load(path: &PathBuf) -> anyhow::Result<Vec<Episode>> {
    let mut reader = DatasetReader::open(path).map_err(|e| bad_input(e.to_string()))?;
    let header = episode_header(reader.metadata());
    let mut episodes = Vec::new();
    for episode in reader.episodes() {
        let episode = episode.map_err(|e| bad_input(e.to_string()))?;
        episodes.push(demo_message(&header, episode));
    }
    if episodes.is_empty() {
        return Err(bad_input(format!("{}: no episodes", path.display())));
    }
    Ok(episodes)
}

pub fn bench(args: BufferBenchArgs) -> anyhow::Result<()> {
    match args.phase {
        Phase::Broadcast => return super::bench_soak::broadcast(&args),
        Phase::Buffer1ep => return super::bench_buffer1ep::buffer1ep(&args),
        _ => {}
    }
    let Some(path) = &args.episodes else {
        return Err(bad_input(
            "--episodes FILE is needed by every phase but broadcast and buffer1ep",
        ));
    };
    let episodes = load(path)?;
    match args.phase {
        Phase::Ranking => ranking(&args, &episodes),
        Phase::Ingest => tokio::runtime::Runtime::new()?.block_on(ingest(&args, episodes)),
        Phase::Soak => {
            // The actors' finished episodes are online ones; the same file is the demos.
            let online = episodes
                .iter()
                .map(|e| Episode {
                    source: EpisodeSource::Online as i32,
                    ..e.clone()
                })
                .collect();
            super::bench_soak::soak(&args, online, episodes)
        }
        Phase::Broadcast | Phase::Buffer1ep => unreachable!("handled above"),
    }
}

/// The `q` quantile of sorted samples (nearest rank).
pub(super) fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn ranking(args: &BufferBenchArgs, episodes: &[Episode]) -> anyhow::Result<()> {
    let mut table = DemoTable::new(DemosConfig {
        capacity: args.capacity,
        ..DemosConfig::default()
    });
    let mut next = episodes.iter().cycle();
    while table.rows() < args.capacity {
        table.insert(vec![next.next().expect("cycle").clone()], Origin::Online);
    }
    let (mut insert_s, mut sample_s) = (Vec::new(), Vec::new());
    let (mut inserted, mut rescored) = (0u64, 0u64);
    let _bar = progress::start("bench buffer: ranking", args.updates as u64, "updates");
    for update in 0..args.updates {
        let mut batch = Vec::new();
        let mut steps = 0;
        while steps < args.steps_per_update {
            let episode = next.next().expect("cycle").clone();
            steps += episode.actions.len();
            batch.push(episode);
        }
        let start = Instant::now();
        let outcome = table.insert(batch, Origin::Online);
        insert_s.push(start.elapsed().as_secs_f64());
        inserted += outcome.episodes;
        rescored += outcome.rescored;
        let start = Instant::now();
        for b in 0..args.bc_batches {
            let seed = (update * args.bc_batches + b) as u64;
            std::hint::black_box(table.sample(args.bc_batch, seed)?);
        }
        sample_s.push(start.elapsed().as_secs_f64());
        progress::set(update as u64 + 1, format!("{} rows", table.rows()));
    }
    table.check_invariants().map_err(|e| anyhow::anyhow!(e))?;
    insert_s.sort_by(f64::total_cmp);
    sample_s.sort_by(f64::total_cmp);
    let total_insert: f64 = insert_s.iter().sum();
    let stats = table.stats();
    println!(
        "{}",
        json!({
            "bench": "buffer-ranking",
            "impl": "rust-incremental",
            "capacity": args.capacity,
            "updates": args.updates,
            "episodes_inserted": inserted,
            "episodes_rescored": rescored,
            "update_insert_ms_mean": total_insert / args.updates as f64 * 1e3,
            "update_insert_ms_p50": percentile(&insert_s, 0.5) * 1e3,
            "update_insert_ms_p99": percentile(&insert_s, 0.99) * 1e3,
            "episode_insert_us_mean": total_insert / inserted as f64 * 1e6,
            "bc_sample_ms_mean": sample_s.iter().sum::<f64>() / args.updates as f64 * 1e3,
            "bc_rows_per_update": args.bc_batches * args.bc_batch,
            "table_rows": stats.rows,
            "table_episodes": stats.episodes,
            "distinct_observations": stats.distinct_observations,
        })
    );
    Ok(())
}

async fn ingest(args: &BufferBenchArgs, episodes: Vec<Episode>) -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("headstart-bench-buffer-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let shm_name = format!("hs-bench-buffer-{}", std::process::id());
    let mut config = ServerConfig {
        snapshot_interval_s: 0,
        ..ServerConfig::default()
    };
    config.demos.capacity = args.capacity;
    let options = ServerOptions {
        data_dir: dir.clone(),
        config,
        shm: (args.via == Via::Shm).then(|| shm_name.clone()),
        verifier: None,
        tls: None,
    };
    let shutdown = CancellationToken::new();
    let ready = server::prepare(&options, shutdown.clone()).await?;
    let shared = Arc::clone(&ready.shared);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let grpc = format!("grpc://{}", listener.local_addr()?);
    let serving = tokio::spawn(server::serve(ready, listener));

    let episodes = Arc::new(episodes);
    let per_call = args.episodes_per_call;
    let total_episodes = (args.actors * args.calls * per_call) as u64;
    let mut obs_bytes = 0u64;
    for i in 0..total_episodes as usize {
        obs_bytes += episodes[i % episodes.len()].observations.len() as u64;
    }
    // Connect everyone first, so the clock measures ingest only.
    let mut clients = Vec::new();
    for actor in 0..args.actors {
        clients.push(match args.via {
            Via::Grpc => Sender::Grpc(
                headstart_buffer_server::client::connect(&grpc, &Default::default()).await?,
            ),
            Via::Shm => {
                let address: Address = format!("shm://{shm_name}").parse()?;
                Sender::Shm(AnyPublisher::connect(&address, &format!("actor-{actor}")).await?)
            }
        });
    }
    let cpu_before = super::bench_soak::cpu_seconds(std::process::id());
    let start = Instant::now();
    let mut tasks = tokio::task::JoinSet::new();
    let mut wire_bytes = 0u64;
    for (actor, mut client) in clients.into_iter().enumerate() {
        let episodes = Arc::clone(&episodes);
        let calls = args.calls;
        let mut batches = Vec::new();
        for call in 0..calls {
            let first = (actor * calls + call) * per_call;
            let batch = EpisodeBatch {
                episodes: (first..first + per_call)
                    .map(|i| episodes[i % episodes.len()].clone())
                    .collect(),
            };
            wire_bytes += batch.encoded_len() as u64;
            batches.push(batch);
        }
        tasks.spawn(async move {
            for batch in batches {
                client.send(batch).await?;
            }
            client.finish().await
        });
    }
    while let Some(result) = tasks.join_next().await {
        result??;
    }
    while shared.accepted_episodes.load(Ordering::Relaxed) < total_episodes {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let elapsed = start.elapsed().as_secs_f64();
    // Clients and server share this process: its CPU time bounds the server's from above.
    let cpu_s = super::bench_soak::cpu_seconds(std::process::id())
        .zip(cpu_before)
        .map(|(after, before)| after - before);
    shutdown.cancel();
    serving.await??;
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "{}",
        json!({
            "bench": "buffer-ingest",
            "via": match args.via { Via::Grpc => "grpc", Via::Shm => "shm" },
            "actors": args.actors,
            "episodes": total_episodes,
            "episodes_per_call": per_call,
            "seconds": elapsed,
            "episodes_per_s": total_episodes as f64 / elapsed,
            "steps_per_s": (obs_bytes / 147) as f64 / elapsed,
            "obs_mb_per_s": obs_bytes as f64 / elapsed / 1e6,
            "wire_mb_per_s": wire_bytes as f64 / elapsed / 1e6,
            "fsync_per_call": true,
            "process_cpu_s": cpu_s,
            "steps_per_process_cpu_s": cpu_s.map(|s| (obs_bytes / 147) as f64 / s),
            "episodes_per_process_cpu_s": cpu_s.map(|s| total_episodes as f64 / s),
        })
    );
    Ok(())
}

enum Sender {
    Grpc(headstart_buffer_server::client::Client),
    Shm(AnyPublisher),
}

impl Sender {
    async fn send(&mut self, batch: EpisodeBatch) -> anyhow::Result<()> {
        match self {
            Self::Grpc(client) => {
                client
                    .submit_episodes(batch)
                    .await
                    .context("SubmitEpisodes")?;
            }
            Self::Shm(publisher) => {
                let message = BulkMessage {
                    kind: Some(bulk_message::Kind::Episodes(batch)),
                    ..Default::default()
                };
                publisher.send(message.encode_to_vec().into()).await?;
            }
        }
        Ok(())
    }

    async fn finish(self) -> anyhow::Result<()> {
        if let Self::Shm(publisher) = self {
            publisher.finish().await?;
        }
        Ok(())
    }
}
