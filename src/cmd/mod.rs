//! One module per subcommand.

pub mod actor;
pub mod bench;
pub mod bench_buffer;
pub mod bench_learner;
pub mod bench_train;
pub mod bench_transport;
pub mod buffer_server;
pub mod check_config;
pub mod collect;
pub mod demos;
pub mod demos_server;
pub mod env;
pub mod env_bench;
pub mod env_procgen;
pub mod eval;
pub mod figures;
pub mod learner;
pub mod learner_batch;
pub mod plot;
pub mod status;
pub mod sweep;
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
