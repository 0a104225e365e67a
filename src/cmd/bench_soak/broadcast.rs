//! `--phase broadcast`: the cost of one weights version reaching N WatchWeights subscribers.
//! Versions go out one at a time; the next is published when every subscriber holds the
//! previous one whole, so each measures a clean fan-out.

use std::time::{Duration, Instant};

use anyhow::Context;
use headstart_proto::v1::{WatchWeightsRequest, Weights};
use headstart_proto::weights::{Reassembler, to_chunks};
use prost::Message;
use serde_json::{Value, json};
use tokio::sync::mpsc;

use super::server::Target;
use super::summary;
use crate::cmd::bench_buffer::BufferBenchArgs;
use crate::cmd::progress;

pub async fn run(
    args: &BufferBenchArgs,
    target: &Target,
    weights: Box<dyn Fn(u64) -> Weights + Send + Sync>,
) -> anyhow::Result<Value> {
    let versions = args.soak.versions;
    let mut publisher = target.connect().await?;
    // Version 0 first, so every subscriber starts from a served version.
    publish(&mut publisher, weights(0)).await?;
    let (arrived_tx, mut arrived) = mpsc::unbounded_channel::<(u64, Instant)>();
    let mut watchers = tokio::task::JoinSet::new();
    for _ in 0..args.actors {
        let mut client = target.connect().await?;
        let arrived = arrived_tx.clone();
        let request = WatchWeightsRequest {
            after_version: 0,
            shm_subscriber: String::new(),
        };
        let mut stream = client
            .watch_weights(request)
            .await
            .context("WatchWeights")?
            .into_inner();
        watchers.spawn(async move {
            let mut joining = Reassembler::stream();
            while let Some(chunk) = stream.message().await? {
                if let Some(whole) = joining.push(chunk)? {
                    // The receiver is gone once the run is over.
                    let _ = arrived.send((whole.version, Instant::now()));
                }
            }
            anyhow::Ok(())
        });
    }
    drop(arrived_tx);
    // Everyone holds version 0 before the clock starts.
    wait_all(&mut arrived, 0, args.actors).await?;
    let _bar = progress::start("bench buffer: broadcast", versions, "versions");
    let (mut fan_out_s, mut delivery_s, mut publish_s) = (Vec::new(), Vec::new(), Vec::new());
    let mut blob_bytes = 0;
    let mut wire_bytes = 0;
    for version in 1..=versions {
        let w = weights(version);
        blob_bytes = w.safetensors.len();
        wire_bytes = to_chunks(&w).iter().map(|c| c.encoded_len()).sum::<usize>();
        let start = Instant::now();
        publish(&mut publisher, w).await?;
        publish_s.push(start.elapsed().as_secs_f64());
        let arrivals = wait_all(&mut arrived, version, args.actors).await?;
        delivery_s.extend(arrivals.iter().map(|at| (*at - start).as_secs_f64()));
        fan_out_s.push(start.elapsed().as_secs_f64());
        progress::set(version, format!("{} subscribers", args.actors));
    }
    watchers.abort_all();
    let fan_out = summary::latency(fan_out_s.clone());
    let mean_fan_out = fan_out_s.iter().sum::<f64>() / fan_out_s.len() as f64;
    Ok(json!({
        "bench": "buffer-broadcast",
        "via": "grpc",
        "subscribers": args.actors,
        "versions": versions,
        "weights_bytes": blob_bytes,
        "wire_bytes_per_delivery": wire_bytes,
        "publish_ms": summary::latency(publish_s),
        "fan_out_ms": fan_out,
        "delivery_ms": summary::latency(delivery_s),
        "fan_out_ms_per_subscriber": mean_fan_out * 1e3 / args.actors as f64,
        "delivered_mb_per_s": (wire_bytes * args.actors) as f64 / mean_fan_out / 1e6,
    }))
}

async fn publish(
    client: &mut headstart_buffer_server::client::Client,
    w: Weights,
) -> anyhow::Result<()> {
    let version = w.version;
    client
        .publish_weights(tokio_stream::iter(to_chunks(&w)))
        .await
        .with_context(|| format!("PublishWeights of version {version}"))?;
    Ok(())
}

/// The arrival instants of `version` at `count` subscribers (older versions' stragglers
/// are skipped; a newer one cannot come before this one is everywhere).
async fn wait_all(
    arrived: &mut mpsc::UnboundedReceiver<(u64, Instant)>,
    version: u64,
    count: usize,
) -> anyhow::Result<Vec<Instant>> {
    let mut at = Vec::with_capacity(count);
    while at.len() < count {
        let next = tokio::time::timeout(Duration::from_secs(120), arrived.recv()).await;
        match next {
            Ok(Some((v, when))) if v == version => at.push(when),
            Ok(Some(_)) => {}
            Ok(None) => anyhow::bail!("every WatchWeights stream ended before version {version}"),
            Err(_) => anyhow::bail!(
                "version {version} reached {} of {count} subscribers in 120 s",
                at.len()
            ),
        }
    }
    Ok(at)
}
