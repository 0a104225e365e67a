//! Expert bot for the MiniGrid tasks: a breadth-first planner over the full level state
//! (agent pose, door states, where every key/ball/box is), executed in the real env.
//!
//! - [`plan`]: a shortest action sequence from the env's current state.
//! - [`run_episode`]: one recorded episode on a level, by the expert (optionally taking a
//!   uniformly random action with probability `epsilon`, then replanning) or by a
//!   uniformly random policy.
//! - [`replay_episode`]: checks a recorded episode against the env, step by step
//!   ([`replay_recording`]: one its recorder may have cut short).

mod episode;
mod model;
mod replay;
mod search;

pub use episode::{DemoPolicy, RecordedEpisode, run_episode};
pub use replay::{ReplayMismatch, replay_episode, replay_recording};

use crate::EnvError;
use crate::minigrid::{Action, MiniGridEnv};

/// States one search may visit before giving up (about 40 bytes each in the search tables).
pub const DEFAULT_MAX_STATES: usize = 4_000_000;

/// Why the bot produced no plan or episode.
#[derive(Debug, thiserror::Error)]
pub enum BotError {
    #[error("the bot cannot model this level: {0}")]
    Unsupported(String),
    #[error("no winning plan within the {max_len} steps left ({explored} states explored)")]
    NoPlan { max_len: u32, explored: usize },
    #[error("search gave up after {explored} states (limit {limit})")]
    TooManyStates { explored: usize, limit: usize },
    #[error("invalid bot option: {0}")]
    InvalidOption(String),
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// A shortest action sequence that wins from the env's current state within the steps
/// left before the time limit, visiting at most `max_states` states.
pub fn plan(env: &MiniGridEnv, max_states: usize) -> Result<Vec<Action>, BotError> {
    let (world, start) =
        model::World::from_env(env).map_err(|unsupported| BotError::Unsupported(unsupported.0))?;
    let max_len = env.max_steps().saturating_sub(env.step_count());
    search::shortest_plan(&world, start, max_len, max_states).map_err(|failure| match failure {
        search::SearchFailure::NoPlan { explored } => BotError::NoPlan { max_len, explored },
        search::SearchFailure::TooManyStates { explored } => BotError::TooManyStates {
            explored,
            limit: max_states,
        },
    })
}
