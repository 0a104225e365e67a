//! PPO, behaviour cloning, pre-training, checkpoints, serial training, and the learner role
//! of a distributed run ([`service`]).
//!
//! Reading order: [`config`] (Table A) -> [`rollout`] (what a batch holds) -> [`gae`] ->
//! [`ppo`] (the loss) -> [`learner`] (the update loop, BC steps) -> [`checkpoint`] ->
//! [`serial`] (vector env + learner in one process).

pub mod adam;
pub mod bc;
pub mod bebold;
pub mod checkpoint;
pub mod config;
pub mod error;
mod fused;
pub mod gae;
pub mod grad;
pub mod learner;
pub mod metrics;
pub mod ppo;
pub mod rollout;
pub mod serial;
pub mod service;
pub mod tensorboard;

pub use bc::{BcBatch, DemoRows, DemoSource};
pub use config::{Backend, BcConfig, PpoConfig};
pub use error::LearnerError;
pub use learner::{Counters, Learner, LearnerConfig, PpoStats, seeded_rng};
pub use rollout::Rollout;
