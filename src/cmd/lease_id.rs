//! `headstart lease-id --server ADDR --holder NAME --max N`: leases an actor id from the
//! buffer server (LeaseActorId) and prints it, a bare number on one line, for an actor that
//! has no ordinal of its own (a Kubernetes Deployment's pod: deploy/entrypoint.sh with
//! `HEADSTART_ACTOR_ID=lease`). The actor then started with `--actor-id N` keeps the lease
//! alive with its heartbeats; the same holder asking again gets the same id.
//!
//! Waits for the server (it may start after the actors) and for a free id (a dead holder's
//! is freed after the server's lease timeout), at most `--wait-s`.

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use headstart_buffer_server::client::{self, Backoff};
use headstart_proto::v1::LeaseActorIdRequest;

use super::bad_input;

#[derive(Args, Debug)]
pub struct LeaseIdArgs {
    /// Buffer server address, `grpc://HOST:PORT`.
    #[arg(long)]
    pub server: String,
    /// Who holds the lease, stable across restarts: a pod name or host name.
    #[arg(long)]
    pub holder: String,
    /// Lease from the ids 0 .. max-1 (a sync run's actors.count).
    #[arg(long)]
    pub max: u32,
    /// Give up after this many seconds without a lease.
    #[arg(long, default_value_t = 300)]
    pub wait_s: u64,
    /// The server's bearer token, when it has one.
    #[command(flatten)]
    pub token: crate::cmd::TokenArgs,
    /// TLS to the server.
    #[command(flatten)]
    pub tls: crate::cmd::TlsArgs,
}

pub fn run(args: LeaseIdArgs) -> anyhow::Result<()> {
    client::endpoint_uri(&args.server).map_err(|e| bad_input(format!("--server: {e}")))?;
    if args.holder.is_empty() {
        return Err(bad_input("--holder: must not be empty"));
    }
    if args.max == 0 {
        return Err(bad_input("--max: must be at least 1"));
    }
    let options = args.tls.options(&args.token)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let id = runtime.block_on(lease(&args, &options))?;
    println!("{id}");
    Ok(())
}

async fn lease(args: &LeaseIdArgs, options: &client::ClientOptions) -> anyhow::Result<u32> {
    let deadline = Instant::now() + Duration::from_secs(args.wait_s);
    let backoff = Backoff::default();
    let mut delay = backoff.initial;
    let request = LeaseActorIdRequest {
        holder: args.holder.clone(),
        max: args.max,
    };
    loop {
        let problem = match client::connect(&args.server, options).await {
            Err(error) => error.to_string(),
            Ok(mut client) => match client.lease_actor_id(request.clone()).await {
                Ok(reply) => return Ok(reply.into_inner().actor_id),
                // Unavailable covers "every id is held": one is freed after the timeout.
                Err(status) if client::retryable(&status) => status.to_string(),
                Err(status) => {
                    return Err(anyhow::Error::new(status)).with_context(|| {
                        format!("LeaseActorId at {} for {:?}", args.server, args.holder)
                    });
                }
            },
        };
        if Instant::now() + delay > deadline {
            anyhow::bail!(
                "no actor id leased from {} within {} s: {problem}",
                args.server,
                args.wait_s
            );
        }
        tracing::info!(%problem, ?delay, "no lease yet; trying again");
        tokio::time::sleep(delay).await;
        delay = backoff.next(delay);
    }
}
