//! Errors of the actor: every one says what went wrong and where.

use headstart_envs::EnvError;
use headstart_policy::PolicyError;

/// What can stop an actor (or fail one rollout).
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// The configuration cannot work (bad task, no envs, overlapping levels, ...).
    #[error("invalid actor config: {0}")]
    Config(String),
    /// The environment rejected an operation.
    #[error("environment: {0}")]
    Env(#[from] EnvError),
    /// The network could not be built or run.
    #[error("policy: {0}")]
    Policy(#[from] PolicyError),
    /// The published weights do not fit this actor's envs, or their chunks do not line up.
    #[error("weights: {0}")]
    Weights(String),
    /// The server address is not `grpc://HOST:PORT`.
    #[error("bad server address {0:?}: expected grpc://HOST:PORT")]
    Address(String),
    /// The connection to the buffer server failed (retried with backoff by [`crate::run`]).
    #[error("cannot reach the buffer server at {address}: {message}")]
    Connect { address: String, message: String },
    /// The buffer server refused a call for a reason retrying cannot fix.
    #[error("the buffer server rejected {call}: {status}")]
    Rejected {
        call: &'static str,
        status: tonic::Status,
    },
    /// The durable state (`--state-dir`) cannot be written, or the file found there cannot
    /// be taken up.
    #[error("actor state: {0}")]
    State(String),
    /// An invariant of the actor itself broke (a bug, not bad input).
    #[error("internal: {0}")]
    Internal(String),
    /// A blocking worker task panicked or was cancelled.
    #[error("worker task failed: {0}")]
    Join(#[from] tokio::task::JoinError),
}
