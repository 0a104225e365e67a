//! Errors of the learner service: each says which step of the run failed.

use headstart_proto::client::ClientError;

use crate::LearnerError;

/// A failure of work the service was given from outside (an evaluation, an export).
pub type HookError = Box<dyn std::error::Error + Send + Sync>;

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Learner(#[from] LearnerError),
    /// The server address or token is bad, or connecting failed for another reason than
    /// the server being away (that is retried).
    #[error(transparent)]
    Client(ClientError),
    /// The buffer server refused a call for a reason retrying cannot fix.
    #[error("{call}: {status}")]
    Rejected {
        call: &'static str,
        status: tonic::Status,
    },
    /// The server answered with something this learner cannot use.
    #[error("{call}: {reason}")]
    Reply { call: &'static str, reason: String },
    /// The run dir holds a checkpoint this learner cannot resume (other arguments, another
    /// role's, unreadable as a checkpoint): the user's to fix (`--fresh` starts over).
    #[error("{0} (--fresh starts over)")]
    Resume(String),
    #[error("--pretrain-steps needs demonstrations, the server's demos table is empty")]
    NoDemos,
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    #[error("{what}: {source}")]
    Hook {
        what: &'static str,
        source: HookError,
    },
    /// A blocking worker task panicked or was cancelled.
    #[error("worker task failed: {0}")]
    Join(#[from] tokio::task::JoinError),
}

impl ServiceError {
    pub(crate) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> Self {
        let what = what.into();
        move |source| ServiceError::Io { what, source }
    }
}
