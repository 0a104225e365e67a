//! `export_state` / `load_state`: a full level snapshot, for diagnosis and for demos whose
//! seed is unknown (docs/MINIGRID.md 4.9, "approach B").

use serde::{Deserialize, Serialize};

use super::env::MiniGridEnv;
use super::grid::Grid;
use super::object::Cell;
use crate::EnvError;

/// Everything `step` depends on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LevelState {
    /// The gym id of the task the level belongs to.
    pub task: String,
    pub grid: Grid,
    pub agent_pos: (usize, usize),
    pub agent_dir: u8,
    pub carrying: Cell,
    pub step_count: u32,
    pub max_steps: u32,
}

impl MiniGridEnv {
    pub fn export_state(&self) -> LevelState {
        LevelState {
            task: self.task.info.gym_id.to_owned(),
            grid: self.grid.clone(),
            agent_pos: self.agent_pos,
            agent_dir: self.agent_dir,
            carrying: self.carrying,
            step_count: self.step_count,
            max_steps: self.task.max_steps,
        }
    }

    /// Replaces the level with `state`, after checking it could have come from this task;
    /// on error nothing changes.
    pub fn load_state(&mut self, state: &LevelState) -> Result<(), EnvError> {
        let invalid = |reason: String| Err(EnvError::InvalidState(reason));
        if state.task != self.task.info.gym_id {
            return invalid(format!(
                "state is for task {}, env runs {}",
                state.task, self.task.info.gym_id
            ));
        }
        let (width, height) = self.task.grid_size();
        if (state.grid.width(), state.grid.height()) != (width, height)
            || state.grid.cells().len() != width * height
        {
            return invalid(format!(
                "grid is {}x{} with {} cells, task needs {width}x{height}",
                state.grid.width(),
                state.grid.height(),
                state.grid.cells().len()
            ));
        }
        let (x, y) = state.agent_pos;
        if x >= width || y >= height {
            return invalid(format!(
                "agent position ({x}, {y}) is outside the {width}x{height} grid"
            ));
        }
        if !state.grid.get(x, y).can_overlap() {
            return invalid(format!(
                "agent stands on {:?} at ({x}, {y})",
                state.grid.get(x, y)
            ));
        }
        if state.agent_dir > 3 {
            return invalid(format!(
                "agent direction {} is not in 0..4",
                state.agent_dir
            ));
        }
        if !(state.carrying.is_empty() || state.carrying.can_pickup()) {
            return invalid(format!("the agent cannot carry {:?}", state.carrying));
        }
        if state.max_steps == 0 {
            return invalid("max_steps must be at least 1".into());
        }
        self.task.max_steps = state.max_steps;
        self.grid.clone_from(&state.grid);
        self.agent_pos = state.agent_pos;
        self.agent_dir = state.agent_dir;
        self.carrying = state.carrying;
        self.step_count = state.step_count;
        Ok(())
    }
}
