//! `headstart_envs._native`: the Rust half of the `headstart_envs` Python package. The
//! gymnasium classes (`python/headstart_envs/`) own numpy arrays; a [`Core`] holds buffer
//! views on them and steps a batch of [`MiniGridEnv`]s straight into them with the GIL
//! released, so the hot path creates no Python object per env.
//!
//! [`MiniGridEnv`]: headstart_envs::minigrid::MiniGridEnv

mod actions;
mod buffers;
mod core;

use headstart_envs::EnvError;
use headstart_envs::minigrid::Task;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// `EnvError` as the Python exception a caller expects: bad arguments are `ValueError`,
/// anything else (a level that failed to generate) `RuntimeError`.
pub(crate) fn to_py_err(error: EnvError) -> PyErr {
    match error {
        EnvError::UnknownTask(_)
        | EnvError::ActionOutOfRange { .. }
        | EnvError::WrongActionCount { .. }
        | EnvError::InvalidOption { .. } => PyValueError::new_err(error.to_string()),
        _ => PyRuntimeError::new_err(error.to_string()),
    }
}

/// Every task as `(name, gym_id, max_steps)`; `name` is the gymnasium id's middle part
/// (`headstart/<name>-v0`): the paper's alias, else the minigrid id without `MiniGrid-`/`-v0`.
#[pyfunction]
fn tasks() -> Vec<(String, &'static str, u32)> {
    Task::all()
        .map(|task| {
            let gym_id = task.info.gym_id;
            let name = task.info.alias.map(str::to_owned).unwrap_or_else(|| {
                gym_id
                    .trim_start_matches("MiniGrid-")
                    .trim_end_matches("-v0")
                    .to_owned()
            });
            (name, gym_id, task.max_steps)
        })
        .collect()
}

#[pymodule(name = "_native")]
fn native(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_function(wrap_pyfunction!(tasks, module)?)?;
    module.add_class::<core::Core>()?;
    Ok(())
}
