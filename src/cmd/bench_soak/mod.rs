//! `headstart bench buffer --phase soak` and `--phase broadcast`: load on a real
//! `headstart buffer-server` process over loopback gRPC, one JSON line at the end.
//!
//! - `soak`: `--actors` simulated actors (each its own connection: WatchWeights, then per
//!   rollout SubmitEpisodes + SubmitRollouts of `--envs x --steps` rows, a Heartbeat a
//!   second), `--demo-submitters` SubmitDemos clients and one learner (NextRollout,
//!   SampleDemos, PublishWeights per update) for `--duration-s`. Reports sustained
//!   episodes/s and rows/s, latency percentiles, the server's RSS series with a verdict
//!   ([`summary::rss_verdict`]), and the acknowledgement check: what the clients had
//!   acknowledged against what the server counts at the end (Stats for online episodes and
//!   rollout chunks, `/metrics` for demos, which RAPID may have evicted since).
//! - `broadcast`: `--actors` WatchWeights subscribers, the learner publishes `--versions`
//!   versions of the `--arch` network one at a time and waits until every subscriber holds
//!   each: bytes and time per delivery.
//!
//! The server is a child process started here (async rollouts, a metrics endpoint, a data
//! dir in /tmp) unless `--server` names one.

mod broadcast;
mod roles;
pub(super) mod server;
mod summary;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use headstart_policy::{ModelSpec, Params, encode_weights};
use headstart_proto::v1::{Episode, ModelSpec as WireSpec, Weights};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde_json::{Value, json};

use super::bench_buffer::BufferBenchArgs;
use super::bench_train::load_average;
use super::{bad_input, progress};
pub(crate) use server::cpu_seconds;
use server::{RssSampler, SpawnOptions, Target};

/// Which network's weights the learner publishes (their size is what matters).
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Arch {
    /// The MiniGrid MLP (147-64-64, actor and critic): ~110 KB.
    Minigrid,
    /// The Procgen IMPALA network (16, 32, 32; fc 256): ~2.5 MB.
    Impala,
}

#[derive(Args)]
pub struct SoakArgs {
    /// Soak: how long the load runs, in seconds.
    #[arg(long, default_value_t = 600)]
    pub duration_s: u64,
    /// Soak/broadcast: load this buffer server (grpc://HOST:PORT) instead of starting one.
    #[arg(long)]
    pub server: Option<String>,
    /// With --server: its pid, for the RSS series.
    #[arg(long, requires = "server")]
    pub server_pid: Option<u32>,
    /// With --server: its metrics endpoint (HOST:PORT), for the demos count.
    #[arg(long, requires = "server")]
    pub server_metrics: Option<String>,
    /// Soak: concurrent SubmitDemos clients.
    #[arg(long, default_value_t = 16)]
    pub demo_submitters: usize,
    /// Soak: demos per SubmitDemos stream.
    #[arg(long, default_value_t = 4)]
    pub demo_episodes_per_call: usize,
    /// Soak: pause of each submitter between its calls, in milliseconds.
    #[arg(long, default_value_t = 250)]
    pub demo_interval_ms: u64,
    /// Soak: envs per simulated actor (a chunk is envs x steps rows).
    #[arg(long, default_value_t = 8)]
    pub envs: usize,
    /// Soak: steps per env in one chunk.
    #[arg(long, default_value_t = 128)]
    pub steps: usize,
    /// Soak: frames a second per actor (0: as fast as the server takes them).
    #[arg(long, default_value_t = 0.0)]
    pub actor_steps_per_s: f64,
    /// Soak: steps the learner asks NextRollout for (default: one chunk per actor).
    #[arg(long)]
    pub learner_steps: Option<usize>,
    /// Soak (spawned server): async mode's `max_policy_lag`.
    #[arg(long, default_value_t = 1)]
    pub max_policy_lag: u64,
    /// Soak (spawned server): replay every demo before accepting it (the server's default).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set, value_name = "true|false")]
    pub verify_demos: bool,
    /// Soak/broadcast: the network whose weights are published.
    #[arg(long, value_enum, default_value_t = Arch::Minigrid)]
    pub arch: Arch,
    /// Soak: seconds between RSS samples.
    #[arg(long, default_value_t = 5)]
    pub rss_interval_s: u64,
    /// Soak: the warm-up, as a fraction of the duration, before RSS must stay flat.
    #[arg(long, default_value_t = 0.2)]
    pub warmup_fraction: f64,
    /// Soak: RSS growth allowed after the warm-up, as a fraction of its value then.
    #[arg(long, default_value_t = 0.1)]
    pub rss_tolerance: f64,
    /// Broadcast: versions to publish.
    #[arg(long, default_value_t = 20)]
    pub versions: u64,
}

/// Encodes the `arch` network's (seeded, initial) parameters as version `v`.
fn weights_maker(arch: Arch) -> anyhow::Result<Box<dyn Fn(u64) -> Weights + Send + Sync>> {
    let (spec, architecture) = match arch {
        Arch::Minigrid => (ModelSpec::minigrid(), "minigrid-mlp"),
        Arch::Impala => (ModelSpec::procgen(), "impala"),
    };
    let params = Params::init(
        &spec,
        &mut Pcg64::seed_from_u64(17),
        &candle_core::Device::Cpu,
    )?;
    let tensors = params.tensor_map();
    let wire = WireSpec {
        architecture: architecture.into(),
        num_actions: spec.num_actions() as u32,
        ..WireSpec::default()
    };
    Ok(Box::new(move |version| Weights {
        version,
        model_spec: Some(wire.clone()),
        safetensors: encode_weights(&spec, version, &tensors)
            .expect("the spec's own initial tensors encode")
            .into(),
    }))
}

fn target(args: &BufferBenchArgs) -> anyhow::Result<Target> {
    let soak = &args.soak;
    match &soak.server {
        Some(grpc) => {
            server::external_target(grpc, soak.server_pid, soak.server_metrics.as_deref())
        }
        None => Target::spawn(&SpawnOptions {
            capacity: args.capacity,
            max_policy_lag: soak.max_policy_lag,
            verify_demos: soak.verify_demos,
        }),
    }
}

pub fn soak(
    args: &BufferBenchArgs,
    online: Vec<Episode>,
    demos: Vec<Episode>,
) -> anyhow::Result<()> {
    let soak = &args.soak;
    if soak.duration_s == 0 || soak.envs == 0 || soak.steps == 0 || soak.rss_interval_s == 0 {
        return Err(bad_input(
            "--duration-s, --envs, --steps and --rss-interval-s must be at least 1",
        ));
    }
    if soak.demo_episodes_per_call == 0 {
        return Err(bad_input("--demo-episodes-per-call must be at least 1"));
    }
    // `--actors 0` is allowed: the learner and submitters alone, beside real
    // `headstart actor` processes on an external `--server`.
    if args.actors == 0 && soak.learner_steps.is_none() {
        return Err(bad_input(
            "--actors 0 needs --learner-steps (the default is one chunk per actor)",
        ));
    }
    if !(0.0..1.0).contains(&soak.warmup_fraction) || soak.rss_tolerance < 0.0 {
        return Err(bad_input(
            "--warmup-fraction must be in [0, 1) and --rss-tolerance at least 0",
        ));
    }
    let weights = weights_maker(soak.arch)?;
    run_and_print(args, async |target: &Target| {
        run_soak(args, target, online, demos, weights).await
    })
}

/// Starts (or reaches) the server `args` names, runs `bench` against it on a fresh
/// runtime, stops the server, and prints the report with the load average before and after.
fn run_and_print(
    args: &BufferBenchArgs,
    bench: impl AsyncFnOnce(&Target) -> anyhow::Result<Value>,
) -> anyhow::Result<()> {
    let load_before = load_average();
    let mut target = target(args)?;
    let runtime = tokio::runtime::Runtime::new()?;
    let report = runtime.block_on(bench(&target));
    drop(runtime);
    target.stop()?;
    let mut report = report?;
    report["load_average_before"] = load_before;
    report["load_average_after"] = load_average();
    println!("{report}");
    Ok(())
}

async fn run_soak(
    args: &BufferBenchArgs,
    target: &Target,
    online: Vec<Episode>,
    demos: Vec<Episode>,
    weights: Box<dyn Fn(u64) -> Weights + Send + Sync>,
) -> anyhow::Result<Value> {
    let soak = &args.soak;
    // Counters before, so a server that already holds data is judged on this run only.
    let before = Counts::read(target).await?;
    // Everyone connects first: the clock measures the load, not the handshakes.
    let mut actor_clients = Vec::with_capacity(args.actors);
    for _ in 0..args.actors {
        actor_clients.push(target.connect().await?);
    }
    let mut submitter_clients = Vec::with_capacity(soak.demo_submitters);
    for _ in 0..soak.demo_submitters {
        submitter_clients.push(target.connect().await?);
    }
    let learner_client = target.connect().await?;
    let duration = Duration::from_secs(soak.duration_s);
    let start = Instant::now();
    let ctx = Arc::new(roles::Ctx {
        deadline: start + duration,
        episodes: online,
        demos,
        envs: soak.envs,
        steps: soak.steps,
        actor_steps_per_s: soak.actor_steps_per_s,
        demo_episodes_per_call: soak.demo_episodes_per_call,
        demo_interval: Duration::from_millis(soak.demo_interval_ms),
        learner_steps: soak
            .learner_steps
            .unwrap_or(args.actors * soak.envs * soak.steps),
        bc_batch: args.bc_batch,
        bc_batches: args.bc_batches,
        weights,
        tally: roles::Tally::default(),
        latency: roles::Latencies::default(),
        published: Default::default(),
    });
    let mut tasks = tokio::task::JoinSet::new();
    for (id, client) in actor_clients.into_iter().enumerate() {
        tasks.spawn(roles::actor(Arc::clone(&ctx), id as u32, client));
    }
    for (id, client) in submitter_clients.into_iter().enumerate() {
        tasks.spawn(roles::submitter(Arc::clone(&ctx), id, client));
    }
    tasks.spawn(roles::learner(Arc::clone(&ctx), learner_client));
    let sampler = RssSampler::start(target.pid, Duration::from_secs(soak.rss_interval_s));
    let _bar = progress::start("bench buffer: soak", soak.duration_s, "s");
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut ended = false;
    while !ended {
        tokio::select! {
            _ = tick.tick() => {
                let elapsed = start.elapsed().as_secs_f64();
                let episodes = ctx.tally.online_episodes.load(Ordering::Relaxed);
                progress::set(
                    elapsed as u64,
                    format!("{:.0} episodes/s, rss {}", episodes as f64 / elapsed.max(1e-9), sampler.last_mib()),
                );
            }
            joined = tasks.join_next() => match joined {
                Some(result) => result??,
                None => ended = true,
            },
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    let rss_series = sampler.stop().await;
    let after = Counts::read(target).await?;
    Ok(report(
        args, &ctx, elapsed, target, &before, &after, rss_series,
    ))
}

/// The server's own counts, read before and after the load.
struct Counts {
    online_episodes: u64,
    chunks_queued: u64,
    chunks_dropped: u64,
    demo_episodes_inserted: Option<u64>,
    demo_table_episodes: u64,
    demo_table_rows: u64,
    /// CPU seconds of the server process and of this one (the clients) so far.
    server_cpu_s: Option<f64>,
    client_cpu_s: Option<f64>,
}

impl Counts {
    async fn read(target: &Target) -> anyhow::Result<Self> {
        let stats = target.stats().await?;
        let metrics = target.scrape()?;
        Ok(Self {
            online_episodes: stats.episodes_total,
            chunks_queued: stats.rollout_chunks_queued,
            chunks_dropped: stats.rollout_chunks_dropped,
            demo_episodes_inserted: metrics.map(|text| {
                server::metric(
                    &text,
                    "headstart_demos_inserted_episodes_total",
                    "source=\"demos\"",
                ) as u64
            }),
            demo_table_episodes: stats.demo_episodes,
            demo_table_rows: stats.demo_rows,
            server_cpu_s: target.pid.and_then(server::cpu_seconds),
            client_cpu_s: server::cpu_seconds(std::process::id()),
        })
    }
}

fn report(
    args: &BufferBenchArgs,
    ctx: &roles::Ctx,
    elapsed: f64,
    target: &Target,
    before: &Counts,
    after: &Counts,
    rss_series: Vec<(f64, u64)>,
) -> Value {
    let soak = &args.soak;
    let t = &ctx.tally;
    let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
    let lat = |m: &std::sync::Mutex<Vec<f64>>| {
        summary::latency(std::mem::take(&mut *m.lock().expect("latency lock")))
    };
    let online_server = after.online_episodes - before.online_episodes;
    let online_lost = get(&t.online_episodes) as i64 - online_server as i64;
    let demos_server = match (before.demo_episodes_inserted, after.demo_episodes_inserted) {
        (Some(b), Some(a)) => Some(a - b),
        _ => None,
    };
    let demos_lost = demos_server.map(|server| get(&t.demo_episodes) as i64 - server as i64);
    // Every acknowledged chunk was taken by the learner, is still queued, or was dropped
    // (stale in async mode, or over max_queued_chunks), and the server counts the last two.
    let chunks_accounted = get(&t.chunks_taken) as i64
        + (after.chunks_queued as i64 - before.chunks_queued as i64)
        + (after.chunks_dropped as i64 - before.chunks_dropped as i64);
    let chunks_lost = get(&t.chunks) as i64 - chunks_accounted;
    let lost_total = online_lost.abs() + chunks_lost.abs() + demos_lost.map_or(0, i64::abs);
    let rule = summary::RssRule {
        warmup_s: soak.duration_s as f64 * soak.warmup_fraction,
        tolerance: soak.rss_tolerance,
        floor_kb: 8 << 10,
    };
    let mut rss = summary::rss_verdict(&rss_series, rule);
    rss["pid"] = json!(target.pid);
    rss["interval_s"] = json!(soak.rss_interval_s);
    rss["series"] = json!(
        rss_series
            .iter()
            .map(|&(t, kb)| json!([t, kb]))
            .collect::<Vec<_>>()
    );
    let errors: serde_json::Map<String, Value> = t
        .errors
        .lock()
        .expect("errors lock")
        .iter()
        .map(|(k, v)| (k.to_string(), json!(v)))
        .collect();
    let online_rows = get(&t.online_rows);
    let chunk_rows = get(&t.chunk_rows);
    let cpu = |a: Option<f64>, b: Option<f64>| a.zip(b).map(|(a, b)| b - a);
    let server_cpu_s = cpu(before.server_cpu_s, after.server_cpu_s);
    let client_cpu_s = cpu(before.client_cpu_s, after.client_cpu_s);
    json!({
        "bench": "buffer-soak",
        "via": "grpc",
        "rollouts_mode": "async",
        "server": if target.spawned() { "spawned" } else { "external" },
        "actors": args.actors,
        "envs_per_actor": soak.envs,
        "steps_per_chunk": soak.steps,
        "actor_steps_per_s": soak.actor_steps_per_s,
        "demo_submitters": soak.demo_submitters,
        "demo_episodes_per_call": soak.demo_episodes_per_call,
        "demo_interval_ms": soak.demo_interval_ms,
        "weights_arch": match soak.arch { Arch::Minigrid => "minigrid", Arch::Impala => "impala" },
        "duration_s": soak.duration_s,
        "elapsed_s": elapsed,
        "episodes_per_s": get(&t.online_episodes) as f64 / elapsed,
        "rows_per_s": (online_rows + chunk_rows) as f64 / elapsed,
        "episode_rows_per_s": online_rows as f64 / elapsed,
        "rollout_rows_per_s": chunk_rows as f64 / elapsed,
        "chunks_per_s": get(&t.chunks) as f64 / elapsed,
        "demo_episodes_per_s": get(&t.demo_episodes) as f64 / elapsed,
        // What one core of the server takes: the rows it ingested per CPU second it used.
        "server_cpu_s": server_cpu_s,
        "server_cores_busy": server_cpu_s.map(|s| s / elapsed),
        "rows_per_server_cpu_s": server_cpu_s.map(|s| (online_rows + chunk_rows) as f64 / s),
        "episodes_per_server_cpu_s": server_cpu_s.map(|s| get(&t.online_episodes) as f64 / s),
        "client_cpu_s": client_cpu_s,
        "latency_ms": {
            "submit_demos": lat(&ctx.latency.submit_demos),
            "sample_demos": lat(&ctx.latency.sample_demos),
            "submit_episodes": lat(&ctx.latency.submit_episodes),
            "submit_rollouts": lat(&ctx.latency.submit_rollouts),
            "next_rollout": lat(&ctx.latency.next_rollout),
            "publish_weights": lat(&ctx.latency.publish_weights),
            "weights_delivery": lat(&ctx.latency.weights_delivery),
        },
        "learner": {
            "updates": get(&t.updates),
            "chunks_taken": get(&t.chunks_taken),
            "rows_taken": get(&t.rows_taken),
            "dropped_stale": get(&t.dropped_stale),
            "sampled_rows": get(&t.sampled_rows),
        },
        "weights": {
            "deliveries": get(&t.weights_deliveries),
            "bytes_delivered": get(&t.weights_bytes_delivered),
        },
        "demos_table": {"episodes": after.demo_table_episodes, "rows": after.demo_table_rows},
        "heartbeats": get(&t.heartbeats),
        "rss": rss,
        "acks": {
            "online_episodes": {"acked": get(&t.online_episodes), "server": online_server, "lost": online_lost},
            "demo_episodes": {"acked": get(&t.demo_episodes), "server": demos_server, "lost": demos_lost},
            "rollout_chunks": {
                "acked": get(&t.chunks),
                "taken": get(&t.chunks_taken),
                "queued": after.chunks_queued,
                "dropped": after.chunks_dropped - before.chunks_dropped,
                "lost": chunks_lost,
            },
            "ack_mismatches": get(&t.ack_mismatches),
            "lost_total": lost_total,
        },
        "errors": errors,
    })
}

pub fn broadcast(args: &BufferBenchArgs) -> anyhow::Result<()> {
    if args.actors == 0 || args.soak.versions == 0 {
        return Err(bad_input("--actors and --versions must be at least 1"));
    }
    let weights = weights_maker(args.soak.arch)?;
    run_and_print(args, async |target: &Target| {
        broadcast::run(args, target, weights).await
    })
}
