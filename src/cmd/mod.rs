//! One module per subcommand, and what several of them share (bad input, level ranges,
//! signals).

use headstart_envs::minigrid::SeedRange;
use tokio_util::sync::CancellationToken;

pub use tls::{ServerTlsArgs, TlsArgs};

pub mod actor;
pub mod bench;
pub mod bench_buffer;
pub mod bench_buffer1ep;
pub mod bench_learner;
pub mod bench_soak;
pub mod bench_train;
pub mod bench_transport;
pub mod buffer_server;
pub mod certs;
pub mod check_config;
pub mod collect;
pub mod delay_proxy;
pub mod demos;
pub mod env;
pub mod env_bench;
pub mod env_procgen;
pub mod eval;
pub mod figures;
pub mod learner;
pub mod lease_id;
pub mod plan;
pub mod plot;
pub mod progress;
pub mod status;
pub mod sweep;
pub mod tls;
pub mod train;
pub mod train_service;

/// Marks an error as the user's input being wrong (exit code 2), as opposed to a failure
/// while doing the work (exit code 1). Wrap it with `anyhow::Error::new(BadInput(..))` or
/// use [`bad_input`].
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// Shorthand for an `anyhow::Error` that exits with code 2.
pub fn bad_input(message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(message.into()))
}

/// The bearer token of a role or client: from `--token-file` (its first line), from the
/// `HEADSTART_TOKEN` environment variable, or from `--token` (which `ps` shows to every
/// user of the host: prefer the other two).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct TokenArgs {
    /// Bearer token (also `HEADSTART_TOKEN`; argv is visible in `ps`: prefer the variable
    /// or --token-file).
    #[arg(long, env = "HEADSTART_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Read the bearer token from this file (its first line; a Docker or Kubernetes secret).
    /// It wins over --token and `HEADSTART_TOKEN` (compose sets the variable, often empty).
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<std::path::PathBuf>,
}

impl TokenArgs {
    /// The token, if one is given; an unreadable or empty file is bad input.
    pub fn resolve(&self) -> anyhow::Result<Option<String>> {
        let Some(path) = &self.token_file else {
            return Ok(self.token.clone().filter(|t| !t.is_empty()));
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| bad_input(format!("--token-file {}: {e}", path.display())))?;
        match text.lines().next().map(str::trim) {
            Some(token) if !token.is_empty() => Ok(Some(token.to_owned())),
            _ => Err(bad_input(format!(
                "--token-file {}: the file holds no token",
                path.display()
            ))),
        }
    }
}

/// `A..B` (half-open, like the paper's seed range 0..10000): seeds A to B-1; bad input
/// naming `flag` unless A < B. Every subcommand's level flags parse here.
pub fn parse_levels(flag: &str, text: &str) -> anyhow::Result<SeedRange> {
    let bad = || {
        bad_input(format!(
            "{flag} {text:?}: expected a seed range A..B with A < B (e.g. 0..10000)"
        ))
    };
    let (start, end) = text.split_once("..").ok_or_else(bad)?;
    let start: u64 = start.trim().parse().map_err(|_| bad())?;
    let end: u64 = end.trim().parse().map_err(|_| bad())?;
    if end <= start {
        return Err(bad());
    }
    SeedRange::new(start, end - start).map_err(|e| bad_input(format!("{flag}: {e}")))
}

/// Cancels `shutdown` on SIGINT or SIGTERM. The roles' crates take a token, not signals:
/// what a signal means is the process's to decide, here, once for every role.
pub async fn cancel_on_signal(shutdown: CancellationToken) {
    let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(term) => term,
        Err(error) => {
            tracing::error!(%error, "cannot install the SIGTERM handler");
            return;
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
        _ = shutdown.cancelled() => {}
    }
    shutdown.cancel();
}

/// Gives candle's CPU thread pool one thread unless the user set `RAYON_NUM_THREADS`. For
/// small batches (an actor's envs, the MiniGrid MLP's minibatches) one thread is faster:
/// more threads spin at barriers and, on a shared host, take cores from the other roles
/// (docs/RUST-STACK.md; docs/BENCHMARKS.md, issue 8). Call it before any thread starts.
pub fn default_to_one_math_thread() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: called first thing in a role's `run`, before its runtime or any other
        // thread exists, so nothing reads the environment concurrently.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
}

/// Whether `error` (or any cause in its chain) is a [`BadInput`]: what tests assert.
#[cfg(test)]
pub fn is_bad_input(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| cause.is::<BadInput>())
}
