//! `headstart status --server ADDR [--json]`: a live run at a glance, from the buffer
//! server's `Stats` RPC. `--json` prints one line
//! `{"frames":..,"version":..,"return_mean100":..,"actors_alive":..,...}` (deploy/ scripts
//! read it); without it, one human-readable line.

use anyhow::Context;
use clap::Args;
use headstart_buffer_server::client::{self, Client};
use headstart_proto::v1::{StatsReply, StatsRequest};
use serde_json::{Value, json};

use super::bad_input;

#[derive(Args, Debug)]
pub struct StatusArgs {
    /// Buffer server, `grpc://HOST:PORT` (or `HOST:PORT`; `grpcs://HOST:PORT`: TLS).
    #[arg(long)]
    pub server: String,
    /// One JSON object on stdout instead of a text line.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub tls: crate::cmd::TlsArgs,
}

/// The fields `status --json` prints (and the train service adds to its metrics rows).
pub fn summary(stats: &StatsReply) -> Value {
    json!({
        "frames": stats.frames,
        "version": stats.weights_version,
        "return_mean100": stats.return_mean100,
        "episodes_in_window": stats.episodes_in_window,
        "episodes_total": stats.episodes_total,
        "actors_alive": stats.actors_alive,
        "demo_rows": stats.demo_rows,
        "demo_episodes": stats.demo_episodes,
        "rollout_chunks_queued": stats.rollout_chunks_queued,
        "rollout_chunks_dropped": stats.rollout_chunks_dropped,
    })
}

/// `return_mean100` for people: the mean of a full window, else how far the window is.
pub fn window_text(stats: &StatsReply) -> String {
    match stats.return_mean100 {
        Some(mean) => format!("{mean:.3}"),
        None => format!(
            "- ({}/100 episodes, {} in all)",
            stats.episodes_in_window, stats.episodes_total
        ),
    }
}

/// One `Stats` call.
pub async fn fetch(client: &mut Client) -> anyhow::Result<StatsReply> {
    Ok(client
        .stats(StatsRequest {})
        .await
        .context("Stats")?
        .into_inner())
}

pub fn run(args: StatusArgs) -> anyhow::Result<()> {
    let address = if args.server.contains("://") {
        args.server.clone()
    } else {
        format!("grpc://{}", args.server)
    };
    client::endpoint_uri(&address).map_err(|e| bad_input(format!("--server: {e}")))?;
    let options = client::ClientOptions {
        token: None,
        tls: args.tls.resolve()?,
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let stats = runtime.block_on(async {
        let mut client = client::connect(&address, &options).await?;
        fetch(&mut client).await
    })?;
    if args.json {
        println!("{}", summary(&stats));
    } else {
        println!(
            "version {} | frames {} | return_mean100 {} | actors alive {} | demos {} rows / {} episodes",
            stats.weights_version,
            stats.frames,
            window_text(&stats),
            stats.actors_alive,
            stats.demo_rows,
            stats.demo_episodes
        );
    }
    Ok(())
}
