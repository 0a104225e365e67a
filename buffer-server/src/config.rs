//! Server configuration: a TOML file (`--config F`), every field optional with the paper's
//! values as defaults (docs/METHOD.md 1.1-1.2).

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use headstart_proto::SyncMode;

/// How the demos table decides which episodes to keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Rank {
    /// Keep the highest RAPID scores; among equal scores the newer episode wins.
    #[default]
    Rapid,
    /// Keep the newest episodes.
    Fifo,
    /// The paper's Buffer_1ep: per level the best return, fewer steps on equal return.
    /// Like the paper's `store_one_episode`, it never applies the row capacity.
    OnePerLevel,
}

/// What happens to offline demonstrations (SubmitDemos) in the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OfflinePolicy {
    /// Ranked together with online episodes (the paper's concurrent IL).
    #[default]
    Ranked,
    /// Never evicted.
    Pinned,
}

/// How a small demo set populates the table (paper, Appendix B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Fill {
    /// "Almost empty": only the demos themselves; online episodes fill the rest.
    #[default]
    AlmostEmpty,
    /// "Filled to max capacity": demos are replicated at random (seeded) until no further
    /// whole copy fits into the capacity.
    Replicate,
}

/// How the rapid ranking orders episodes of (nearly) equal score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TieBreak {
    /// Exactly equal scores: the newer episode wins; scores are otherwise untouched.
    #[default]
    Newer,
    /// The paper's code (`sort_and_drop`): rank by `S - 1e-10 * longevity`, where longevity
    /// counts the episodes inserted since a row entered. Old episodes lose up to 1e-10 per
    /// later insertion, so after 10^5-10^6 insertions the term is as large as the w2 global
    /// bonus differences and can reorder scores that are not equal.
    Longevity,
}

/// The demos table.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemosConfig {
    /// Capacity in (s,a) rows.
    pub capacity: usize,
    pub rank: Rank,
    /// Weight of S_ext (the undiscounted return).
    pub w0: f64,
    /// Weight of S_local (unique observations / length).
    pub w1: f64,
    /// Weight of S_global (mean of 1/sqrt(N(obs))).
    pub w2: f64,
    pub offline: OfflinePolicy,
    pub fill: Fill,
    /// The paper's row-level truncation: the episode at the cut-off may survive partially
    /// (its first steps are kept). Off: only whole episodes are kept.
    pub row_truncation: bool,
    /// Rapid mode: how near-equal scores are ordered.
    pub tie_break: TieBreak,
    /// Seeds the replication draws.
    pub seed: u64,
    /// Observation bytes (MiB) the table holds as received; episodes stored beyond it are
    /// held LZ4-compressed row by row (Procgen's Buffer_1ep table has no row cap).
    pub obs_memory_budget_mb: u64,
}

/// `demos.obs_memory_budget_mb` unless set: 1 GiB of observations as received (a
/// MiniGrid table of 10k rows holds 1.5 MB).
pub const DEFAULT_OBS_MEMORY_BUDGET_MB: u64 = 1024;

impl Default for DemosConfig {
    fn default() -> Self {
        Self {
            capacity: 10_000,
            rank: Rank::Rapid,
            w0: 1.0,
            w1: 0.1,
            w2: 0.001,
            offline: OfflinePolicy::Ranked,
            fill: Fill::AlmostEmpty,
            row_truncation: false,
            tie_break: TieBreak::Newer,
            seed: 0,
            obs_memory_budget_mb: DEFAULT_OBS_MEMORY_BUDGET_MB,
        }
    }
}

/// The rollouts table.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RolloutsConfig {
    pub mode: SyncMode,
    /// Async mode: chunks with `version < v - max_policy_lag` are dropped.
    pub max_policy_lag: u64,
    /// How long NextRollout waits for missing actors when the request says 0.
    pub timeout_ms: u64,
    /// Chunks held at most; the oldest are dropped (and counted) beyond it.
    pub max_queued_chunks: usize,
}

impl Default for RolloutsConfig {
    fn default() -> Self {
        Self {
            mode: SyncMode::Sync,
            max_policy_lag: 1,
            timeout_ms: 30_000,
            max_queued_chunks: 4096,
        }
    }
}

/// What a submission must look like. Unset fields are fixed by the first accepted data.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidationConfig {
    pub env_id: Option<String>,
    pub obs_shape: Option<Vec<u32>>,
    /// Size of the action space; default from the env id (MiniGrid 7, Procgen 15).
    pub num_actions: Option<u32>,
    /// Longest episode accepted.
    pub max_episode_steps: usize,
    /// Most episodes in one call (a SubmitDemos stream or an EpisodeBatch).
    pub max_episodes_per_call: usize,
    /// Most observation bytes in one call.
    pub max_bytes_per_call: usize,
}

impl Default for ValidationConfig {
    fn default() -> Self {
        Self {
            env_id: None,
            obs_shape: None,
            num_actions: None,
            max_episode_steps: 100_000,
            max_episodes_per_call: 1_000_000,
            max_bytes_per_call: 4 << 30,
        }
    }
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServerConfig {
    pub demos: DemosConfig,
    pub rollouts: RolloutsConfig,
    pub validation: ValidationConfig,
    /// When set, write RPCs need `authorization: Bearer <token>`.
    pub auth_token: Option<String>,
    /// Seconds between periodic snapshots (0: only on shutdown and on request).
    pub snapshot_interval_s: u64,
    /// Heartbeats older than this many seconds do not count an actor as alive.
    pub heartbeat_timeout_s: u64,
    /// A leased actor id (LeaseActorId) whose holder and actor have been silent this many
    /// seconds goes to the next holder that asks; no lease goes out in the first this many
    /// seconds after start, while the running actors' heartbeats come back.
    pub lease_timeout_s: u64,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            demos: DemosConfig::default(),
            rollouts: RolloutsConfig::default(),
            validation: ValidationConfig::default(),
            auth_token: None,
            snapshot_interval_s: 60,
            heartbeat_timeout_s: 10,
            lease_timeout_s: 15,
        }
    }
}

/// A config file that cannot be read or parsed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("invalid config {path}: {message}")]
    Invalid { path: String, message: String },
}

impl ServerConfig {
    /// Reads and checks a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::parse(&text).map_err(|message| ConfigError::Invalid {
            path: shown,
            message,
        })
    }

    /// Parses and checks TOML text.
    pub fn parse(text: &str) -> Result<Self, String> {
        let config: Self = toml::from_str(text).map_err(|error| error.to_string())?;
        config.check()?;
        Ok(config)
    }

    /// Values no table can work with.
    pub fn check(&self) -> Result<(), String> {
        if self.demos.capacity == 0 {
            return Err("demos.capacity must be at least 1".into());
        }
        for (name, w) in [
            ("w0", self.demos.w0),
            ("w1", self.demos.w1),
            ("w2", self.demos.w2),
        ] {
            if !w.is_finite() {
                return Err(format!("demos.{name} must be finite"));
            }
        }
        if self.lease_timeout_s == 0 {
            return Err("lease_timeout_s must be at least 1".into());
        }
        if self.validation.max_episode_steps == 0 {
            return Err("validation.max_episode_steps must be at least 1".into());
        }
        Ok(())
    }
}
