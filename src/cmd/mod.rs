//! One module per subcommand.

pub mod actor;
pub mod bench;
pub mod bench_buffer;
pub mod bench_learner;
pub mod bench_transport;
pub mod buffer_server;
pub mod check_config;
pub mod demos;
pub mod demos_server;
pub mod env;
pub mod env_procgen;
pub mod learner;
pub mod learner_batch;
pub mod plot;
pub mod status;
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
