//! headstart's actors (docs/ARCHITECTURE.md, "The cycle"): each process steps K envs of one task
//! with the latest published weights (CPU inference, batched over its envs), samples every
//! env slot's actions from that slot's own seeded generator, and streams rollout chunks and
//! finished episodes to the buffer server. Sync mode waits for version v+1 after a rollout
//! of version v; async mode acts with whatever is newest. An evaluator plays held-out test
//! levels once per new version and reports test return and success.
//!
//! - [`collect_rollout`]: the pure, synchronous rollout core (no network);
//! - [`evaluate`]: the pure evaluation core ([`evaluate_levels`]: fixed levels per episode);
//! - [`run`]: the process loop (connect, weights, rollouts, heartbeats, reconnect with backoff).
//!
//! Set `RAYON_NUM_THREADS=1` in actor processes: inference batches are small and several
//! actors share a host (docs/RUST-STACK.md).

pub mod client;
pub mod config;
pub mod env;
pub mod error;
pub mod evaluate;
pub mod policy;
pub mod resume;
pub mod rng;
pub mod rollout;
pub mod service;
pub mod slots;
pub mod uplink;

pub use config::{ActorConfig, Backoff, Role, SyncMode};
pub use env::{build_env, build_level_env};
pub use error::ActorError;
pub use evaluate::{
    ActionChoice, EpisodeResult, Evaluation, episode_level, evaluate_levels, spread_levels,
};
pub use headstart_policy::Act;
pub use policy::Policy;
pub use rng::{eval_slot_rng, slot_rng};
pub use rollout::{Collected, collect_rollout};
pub use service::{ActorEvent, ActorReport, run, run_with_events};
pub use slots::{EnvInfo, PartialEpisode, Slots};
