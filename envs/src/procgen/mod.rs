//! Procgen, the real games: procgen's own `libenv.so` (from the `procgen-mirror` wheel)
//! driven through gym3's libenv C API, with no Python in the loop (docs/PROCGEN.md).
//!
//! - [`locate`]: finds the installed library and assets (`HEADSTART_PROCGEN_LIB`, or ask
//!   the venv's Python);
//! - [`ProcgenLibrary`]: loads it once per process and never unloads it;
//! - [`ProcgenOptions`] and [`Game`]: every option validated in Rust, because libenv
//!   `exit()`s the process on bad input;
//! - [`LibenvHandle`]: one libenv vector env with fixed-address buffers;
//! - [`ProcgenVecEnv`]: the [`crate::VecEnv`] for `procgen:<game>`.

mod buffer;
mod error;
mod ffi;
mod game;
mod handle;
mod library;
pub mod locate;
mod options;
mod state;
mod vec_env;

pub use error::ProcgenError;
pub use game::{DistributionMode, Game};
pub use handle::{LibenvHandle, OBS_BYTES, OBS_SHAPE};
pub use library::ProcgenLibrary;
pub use locate::LibraryLocation;
pub use options::{MAX_ENVS_PER_HANDLE, MAX_THREADS_PER_HANDLE, NUM_ACTIONS, ProcgenOptions};
pub use vec_env::ProcgenVecEnv;
