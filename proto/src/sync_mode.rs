//! How actors and learner hand rollouts over, as every role names it: the run config's
//! `actors.mode`, the buffer server's `rollouts.mode`, the actor's `--mode`.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Sync (the paper): after a rollout of version v an actor waits for v+1, and the learner
/// trains on chunks of the newest version only. Async: actors act with whatever weights
/// are newest and never wait (after the first); chunks up to a policy lag are kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SyncMode {
    #[default]
    Sync,
    Async,
}

impl SyncMode {
    pub fn as_str(self) -> &'static str {
        match self {
            SyncMode::Sync => "sync",
            SyncMode::Async => "async",
        }
    }
}

impl fmt::Display for SyncMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A mode name that is neither `sync` nor `async`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown mode {0:?}: expected sync or async")]
pub struct UnknownSyncMode(pub String);

impl FromStr for SyncMode {
    type Err = UnknownSyncMode;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "sync" => Ok(SyncMode::Sync),
            "async" => Ok(SyncMode::Async),
            other => Err(UnknownSyncMode(other.to_owned())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_others_are_refused() {
        for mode in [SyncMode::Sync, SyncMode::Async] {
            assert_eq!(mode.as_str().parse::<SyncMode>().unwrap(), mode);
            let json = serde_json::to_string(&mode).unwrap();
            assert_eq!(json, format!("\"{mode}\""));
        }
        assert!("Sync".parse::<SyncMode>().is_err());
    }
}
