//! `headstart demos submit F --server grpc://ADDR` and `demos stats --server grpc://ADDR`:
//! a dataset file streamed into a live buffer server's SubmitDemos, and the server's demos
//! table summarised like `demos stats FILE` (the paper's buffer table).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use headstart_buffer_server::client;
use headstart_proto::dataset::{DatasetMetadata, DatasetReader, DatasetSource};
use headstart_proto::v1::{
    ActionOrder, Episode, EpisodeSource, ObsDtype, ObsSpec, RngBackend, StatsRequest,
};
use serde_json::json;
use tokio_stream::wrappers::ReceiverStream;

use super::bad_input;

#[derive(Args)]
pub struct SubmitArgs {
    /// Dataset to stream (.safetensors).
    pub file: PathBuf,
    /// Buffer server, grpc://HOST:PORT.
    #[arg(long)]
    pub server: String,
    /// Bearer token for the server's write RPCs.
    #[arg(long, env = "HEADSTART_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
}

/// The proto enums for the dataset's metadata strings.
fn episode_header(metadata: &DatasetMetadata) -> Episode {
    let rng = match metadata.rng_backend.as_str() {
        "numpy" => RngBackend::Numpy,
        "gym021" => RngBackend::Gym021,
        "procgen" => RngBackend::Procgen,
        _ => RngBackend::Unspecified,
    };
    let order = match metadata.action_order.as_str() {
        "upstream" => ActionOrder::Upstream,
        "paper" => ActionOrder::Paper,
        "procgen" => ActionOrder::Procgen,
        _ => ActionOrder::Unspecified,
    };
    let source = match metadata.source {
        DatasetSource::Bot => EpisodeSource::Bot,
        DatasetSource::Import => EpisodeSource::Import,
        DatasetSource::Online => EpisodeSource::Online,
        DatasetSource::Random => EpisodeSource::Random,
    };
    Episode {
        env_id: metadata.env_id.clone(),
        rng: rng as i32,
        action_order: order as i32,
        obs_spec: Some(ObsSpec {
            shape: metadata.obs_shape.iter().map(|&d| d as u32).collect(),
            dtype: ObsDtype::U8 as i32,
        }),
        source: source as i32,
        ..Episode::default()
    }
}

pub fn submit(args: &SubmitArgs) -> anyhow::Result<()> {
    let mut reader = DatasetReader::open(&args.file).map_err(|e| bad_input(e.to_string()))?;
    let header = episode_header(reader.metadata());
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async {
        let mut client = client::connect(&args.server, args.token.as_deref())
            .await
            .map_err(|e| match e {
                client::ClientError::Connect { .. } => anyhow::Error::new(e),
                other => bad_input(other.to_string()),
            })?;
        // A reader thread feeds the stream one episode at a time (bounded: the file can be
        // larger than memory).
        let (tx, rx) = tokio::sync::mpsc::channel::<Episode>(16);
        let reading = tokio::task::spawn_blocking(move || -> anyhow::Result<()> {
            for episode in reader.episodes() {
                let episode = episode.map_err(|e| bad_input(e.to_string()))?;
                let message = Episode {
                    level_seed: episode.level_seed,
                    observations: episode.obs.into(),
                    actions: episode.actions.into(),
                    terminated: episode.episode_return > 0.0,
                    rewards: episode.rewards,
                    ..header.clone()
                };
                if tx.blocking_send(message).is_err() {
                    break; // the call failed; its status says why
                }
            }
            Ok(())
        });
        let reply = client.submit_demos(ReceiverStream::new(rx)).await;
        reading.await??;
        let ack = match reply {
            Ok(ack) => ack.into_inner(),
            Err(status)
                if matches!(
                    status.code(),
                    tonic::Code::InvalidArgument | tonic::Code::Unauthenticated
                ) =>
            {
                return Err(bad_input(format!("server rejected the dataset: {}", status.message())));
            }
            Err(status) => return Err(anyhow::anyhow!("SubmitDemos failed: {status}")),
        };
        println!(
            "{}",
            json!({"file": args.file.display().to_string(), "accepted": ack.accepted, "rows": ack.rows})
        );
        Ok(())
    })
}

/// `demos stats --server ADDR [--json]`.
pub fn stats(server: &str, as_json: bool) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new()?;
    let reply = runtime.block_on(async {
        let mut client = client::connect(server, None).await.map_err(|e| match e {
            client::ClientError::Connect { .. } => anyhow::Error::new(e),
            other => bad_input(other.to_string()),
        })?;
        client
            .stats(StatsRequest {})
            .await
            .map(|r| r.into_inner())
            .context("Stats failed")
    })?;
    let per_level = if reply.demo_levels == 0 {
        0.0
    } else {
        reply.demo_episodes as f64 / reply.demo_levels as f64
    };
    if as_json {
        println!(
            "{}",
            json!({
                "server": server,
                "episodes": reply.demo_episodes,
                "rows": reply.demo_rows,
                "levels": reply.demo_levels,
                "trajectories_per_level": per_level,
                "mean_return": reply.demo_mean_return,
                "mean_length": reply.demo_mean_length,
                "distinct_observations": reply.distinct_observations,
                "weights_version": reply.weights_version,
                "rollout_chunks_queued": reply.rollout_chunks_queued,
                "rollout_chunks_dropped": reply.rollout_chunks_dropped,
            })
        );
        return Ok(());
    }
    println!("{server} (demos table)");
    println!("  #levels               {}", reply.demo_levels);
    println!("  trajectories / level  {per_level:.2}");
    println!("  mean (s,a) / traj     {:.2}", reply.demo_mean_length);
    println!("  mean return           {:.3}", reply.demo_mean_return);
    println!(
        "  episodes / rows       {} / {}",
        reply.demo_episodes, reply.demo_rows
    );
    Ok(())
}
