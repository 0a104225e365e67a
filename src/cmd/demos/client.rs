//! `headstart demos submit F --server grpc://ADDR` and `demos stats --server grpc://ADDR`:
//! a dataset file streamed into a live buffer server's SubmitDemos, and the server's demos
//! table summarised like `demos stats FILE` (the paper's buffer table).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use headstart_buffer_server::client;
use headstart_buffer_server::demos::dataset::{demo_message, episode_header};
use headstart_proto::dataset::DatasetReader;
use headstart_proto::v1::{Episode, StatsRequest};
use serde_json::json;
use tokio_stream::wrappers::ReceiverStream;

use crate::cmd::bad_input;

#[derive(Args)]
pub struct SubmitArgs {
    /// Dataset to stream (.safetensors).
    pub file: PathBuf,
    /// Buffer server, grpc://HOST:PORT.
    #[arg(long)]
    pub server: String,
    /// Submit one trajectory on each of the dataset's first N levels (the paper's low-data
    /// runs, Appendix B: 1 to 20 levels; the first trajectory of each level in file order).
    #[arg(long, value_name = "N", conflicts_with = "levels")]
    pub trajectories: Option<usize>,
    /// Submit one trajectory on each of these levels (level seeds, comma-separated): the
    /// first trajectory of each level in file order.
    #[arg(long, value_name = "SEED,...", value_delimiter = ',')]
    pub levels: Option<Vec<u64>>,
    /// The server's bearer token, when it has one.
    #[command(flatten)]
    pub token: crate::cmd::TokenArgs,
    #[command(flatten)]
    pub tls: crate::cmd::TlsArgs,
}

pub fn submit(args: &SubmitArgs) -> anyhow::Result<()> {
    let mut reader = DatasetReader::open(&args.file).map_err(|e| bad_input(e.to_string()))?;
    let header = episode_header(reader.metadata());
    let picked: Vec<usize> = match (args.trajectories, &args.levels) {
        (_, Some(levels)) => reader.one_per_listed_level(levels).map_err(|refused| {
            bad_input(format!("--levels: {}: {refused}", args.file.display()))
        })?,
        (None, None) => (0..reader.num_episodes()).collect(),
        (Some(0), None) => return Err(bad_input("--trajectories must be at least 1")),
        (Some(n), None) => reader.one_per_level(n).ok_or_else(|| {
            let levels: std::collections::HashSet<_> = reader.level_seeds().iter().collect();
            bad_input(format!(
                "--trajectories {n}: {} holds only {} levels (one trajectory per level is taken)",
                args.file.display(),
                levels.len()
            ))
        })?,
    };
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async {
        let options = args.tls.options(&args.token)?;
        let mut client = connect(&args.server, &options).await?;
        // A reader thread feeds the stream one episode at a time (bounded: the file can be
        // larger than memory).
        let (tx, rx) = tokio::sync::mpsc::channel::<Episode>(16);
        let reading = tokio::task::spawn_blocking(move || -> anyhow::Result<()> {
            for index in picked {
                let episode = reader
                    .read_episode(index)
                    .map_err(|e| bad_input(e.to_string()))?;
                // The same messages `train --serial` fills its copy of the table with.
                let message = demo_message(&header, episode);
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

/// Connects; a bad address, token or TLS file is bad input, a server that is not there (or
/// whose certificate is not trusted) is not.
async fn connect(server: &str, options: &client::ClientOptions) -> anyhow::Result<client::Client> {
    client::connect(server, options).await.map_err(|e| match e {
        client::ClientError::Connect { .. } | client::ClientError::Untrusted { .. } => {
            anyhow::Error::new(e)
        }
        other => bad_input(other.to_string()),
    })
}

/// `demos stats --server ADDR [--json]`.
pub fn stats(server: &str, tls: &crate::cmd::TlsArgs, as_json: bool) -> anyhow::Result<()> {
    let options = client::ClientOptions {
        token: None,
        tls: tls.resolve()?,
    };
    let runtime = tokio::runtime::Runtime::new()?;
    let reply = runtime.block_on(async {
        let mut client = connect(server, &options).await?;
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
