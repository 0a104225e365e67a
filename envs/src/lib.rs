//! MiniGrid port, Procgen loader, vector envs, level sampling, RNG backends, expert bot.

pub mod bot;
mod error;
pub mod minigrid;
pub mod procgen;
pub mod vector;

pub use error::EnvError;
pub use vector::{EpisodeRecord, Replayed, SlotState, VecEnv};
