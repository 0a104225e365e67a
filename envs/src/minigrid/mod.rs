//! MiniGrid in Rust: the paper's four tasks plus small test envs, seed-exact and
//! behaviour-identical to Farama `minigrid==3.2.0` (docs/MINIGRID.md).
//!
//! - [`MiniGridEnv`]: one env; `reset(seed)`, `step(action)`, the full level state readable
//!   through [`MiniGridEnv::grid`] & co., [`MiniGridEnv::export_state`] / `load_state`.
//! - [`MiniGridVecEnv`]: the [`crate::VecEnv`] with auto-reset and a [`LevelSampler`].
//! - [`RngKind`]: `numpy` (minigrid 3.x) or `gym021` (the paper's levels);
//!   [`ActionOrder`]: `upstream` or `paper`.

mod action;
pub mod digest;
mod env;
mod generate;
mod grid;
mod mission;
mod object;
mod observation;
mod rng;
mod sampler;
mod state;
mod task;
mod vector;

pub use action::{Action, ActionOrder, NUM_ACTIONS};
pub use env::{MiniGridEnv, StepOutcome};
pub use grid::Grid;
pub use object::{BoxContents, Cell, Color, DoorState, type_index};
pub use observation::{DIRECTION_VECTORS, IMAGE_BYTES, VIEW_SIZE};
pub use rng::{Gym021Mt19937, IntegerSource, LevelRng, NumpyPcg64, RngKind};
pub use sampler::{LevelSampler, SeedRange};
pub use state::LevelState;
pub use task::{Generator, Task, TaskInfo};
pub use vector::{MiniGridVecEnv, VecEnvConfig};
