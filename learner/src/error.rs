//! Errors of the learner: each names what was wrong and where.

use headstart_policy::PolicyError;

#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Env(#[from] headstart_envs::EnvError),
    /// A configuration value is out of range.
    #[error("invalid config `{name}`: {reason}")]
    Config { name: &'static str, reason: String },
    /// A rollout batch is inconsistent with itself or with the model.
    #[error("rollout batch: {0}")]
    Rollout(String),
    /// Behaviour cloning was asked for but there are no demonstrations, or they do not fit the model.
    #[error("demonstrations: {0}")]
    Demos(String),
    /// A checkpoint could not be written or read.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: String, reason: String },
    #[error("i/o on {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

impl LearnerError {
    pub(crate) fn config(name: &'static str, reason: impl Into<String>) -> Self {
        LearnerError::Config {
            name,
            reason: reason.into(),
        }
    }
}
