//! Errors of the environment layer: every bad input is named, nothing panics.

/// What went wrong creating or stepping an environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("unknown task id {0:?}")]
    UnknownTask(String),
    #[error("action {action} for env slot {env_index} is out of range 0..{num_actions}")]
    ActionOutOfRange {
        env_index: usize,
        action: u8,
        num_actions: usize,
    },
    #[error("expected {expected} actions (one per env slot), got {got}")]
    WrongActionCount { expected: usize, got: usize },
    #[error("invalid option {name}: {reason}")]
    InvalidOption { name: String, reason: String },
    #[error("level generation for {task} (seed {seed:?}) failed: {reason}")]
    LevelGeneration {
        task: String,
        seed: Option<u64>,
        reason: String,
    },
    #[error("invalid level state: {0}")]
    InvalidState(String),
    #[error(transparent)]
    Procgen(#[from] crate::procgen::ProcgenError),
}
