//! `headstart buffer-server`: the rendezvous of actors and learner (buffer-server crate).
//!
//! Prints one JSON line `{"event":"ready","address":"127.0.0.1:PORT",...}` on stdout once
//! it serves (so `--listen 127.0.0.1:0` works for tests; its `grpc` is `grpcs://...` when
//! it serves TLS), and `{"event":"stopped"}` after
//! a clean shutdown (SIGINT/SIGTERM), which writes a final snapshot. Offline demos are
//! replayed on their levels before they are accepted (`--verify-demos`, [`verifier`]).

mod verifier;

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use clap::Args;
use headstart_buffer_server::config::ServerConfig;
use headstart_buffer_server::server::{self, ServerOptions};
use headstart_buffer_server::verify::DemoVerifier;
use serde_json::json;
use tokio_util::sync::CancellationToken;

use super::bad_input;

#[derive(Args)]
pub struct BufferServerArgs {
    /// gRPC address to serve on (`grpc://` prefix optional); only loopback unless told otherwise.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub listen: String,
    /// Also take bulk uplinks (episodes, rollout chunks) over shared memory as `shm://NAME`.
    #[arg(long)]
    pub shm: Option<String>,
    /// Where the demos table lives (write-ahead log + snapshots).
    #[arg(long)]
    pub data_dir: PathBuf,
    /// TOML config (demos/rollouts/validation sections; see buffer-server/src/config.rs).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Serve Prometheus metrics on this address (`/metrics`).
    #[arg(long)]
    pub metrics: Option<SocketAddr>,
    /// Replay every offline demonstration (SubmitDemos) on its level before accepting it:
    /// observations and rewards must match byte for byte (MiniGrid; Procgen episodes are
    /// not replayed). `false` for a server of env ids this build does not know.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set, value_name = "true|false")]
    pub verify_demos: bool,
    /// The token every call but Stats needs (overrides `auth_token` of the config).
    #[command(flatten)]
    pub token: crate::cmd::TokenArgs,
    /// TLS: with --tls-cert and --tls-key every service on --listen speaks only TLS.
    #[command(flatten)]
    pub tls: crate::cmd::ServerTlsArgs,
}

pub fn run(args: BufferServerArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => ServerConfig::load(path).map_err(|e| bad_input(e.to_string()))?,
        None => ServerConfig::default(),
    };
    if let Some(token) = args.token.resolve()? {
        config.auth_token = Some(token);
    }
    let listen = args.listen.strip_prefix("grpc://").unwrap_or(&args.listen);
    let listen: SocketAddr = listen
        .parse()
        .map_err(|_| bad_input(format!("--listen {:?}: expected HOST:PORT", args.listen)))?;
    if let Some(name) = &args.shm
        && (name.is_empty() || name.contains('/'))
    {
        return Err(bad_input(format!("--shm {name:?}: expected a plain name")));
    }
    let tls = args.tls.resolve()?;
    fix_mmap_threshold();
    let runtime = tokio::runtime::Runtime::new().context("starting the tokio runtime")?;
    runtime.block_on(serve(args, config, listen, tls))
}

/// Buffers above this size get their own mapping, returned to the system when freed.
const MMAP_THRESHOLD_BYTES: i32 = 128 * 1024;

/// glibc raises its mmap threshold after the first large free (up to 32 MiB), so later
/// multi-MB buffers (each snapshot's, large calls') come from heap arenas it does not give
/// back, and a long-running server's RSS climbs one step per snapshot (docs/BENCHMARKS.md,
/// "Load and soak"). A fixed threshold keeps them in mappings that are unmapped when freed.
/// A `MALLOC_MMAP_THRESHOLD_` in the environment (glibc's own tunable) wins.
fn fix_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_none() {
        // SAFETY: mallopt only changes an allocator parameter (it takes the arenas' locks).
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES);
        }
    }
}

async fn serve(
    args: BufferServerArgs,
    config: ServerConfig,
    listen: SocketAddr,
    tls: Option<server::ServerTls>,
) -> anyhow::Result<()> {
    if let Some(addr) = args.metrics {
        server::install_metrics(addr).context("starting the metrics endpoint")?;
    }
    let shutdown = CancellationToken::new();
    let scheme = if tls.is_some() { "grpcs" } else { "grpc" };
    let options = ServerOptions {
        tls,
        data_dir: args.data_dir.clone(),
        config,
        shm: args.shm.clone(),
        verifier: args
            .verify_demos
            .then(|| Arc::new(verifier::MiniGridReplay) as Arc<dyn DemoVerifier>),
    };
    let ready = match server::prepare(&options, shutdown.clone()).await {
        Ok(ready) => ready,
        Err(error @ server::ServerError::Tls(_)) => return Err(bad_input(error.to_string())),
        Err(error) => return Err(error).context("restoring the buffer server's state"),
    };
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .with_context(|| format!("binding {listen}"))?;
    let address = listener.local_addr()?;
    println!(
        "{}",
        json!({
            "event": "ready",
            "address": address.to_string(),
            "grpc": format!("{scheme}://{address}"),
            "tls": scheme == "grpcs",
            "shm": args.shm.as_ref().map(|n| format!("shm://{n}")),
            "data_dir": args.data_dir.display().to_string(),
            "restored_episodes": ready.recovery.snapshot_episodes,
            "replayed_records": ready.recovery.replayed_records,
        })
    );
    std::io::stdout().flush()?;
    tokio::spawn(super::cancel_on_signal(shutdown));
    server::serve(ready, listener).await?;
    println!("{}", json!({"event": "stopped"}));
    Ok(())
}
