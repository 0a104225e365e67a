//! Task ids (gym ids and the paper's short aliases) and their fixed parameters.

use std::fmt;

use crate::EnvError;

/// Which generator builds the level, with its constructor arguments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Generator {
    Empty {
        size: usize,
    },
    DoorKey {
        size: usize,
    },
    KeyCorridor {
        room_size: usize,
        num_rows: usize,
    },
    MultiRoom {
        min_rooms: usize,
        max_rooms: usize,
        max_room_size: usize,
    },
    /// ObstructedMaze 1Dl/1Dlh/1Dlhb: two rooms side by side.
    ObstructedMaze1D {
        key_in_box: bool,
        blocked: bool,
    },
    /// ObstructedMaze 2Dl/2Dlh/2Dlhb: the Full family with one quarter, agent in room (2,1).
    ObstructedMaze2D {
        key_in_box: bool,
        blocked: bool,
    },
}

/// One registered task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TaskInfo {
    /// The gym id, e.g. `MiniGrid-ObstructedMaze-1Dlhb-v0`.
    pub gym_id: &'static str,
    /// The paper's short name where it has one (O1Dlhb, O2Dlh, MN7S8, MN12S10).
    pub alias: Option<&'static str>,
    pub generator: Generator,
}

const TASKS: &[TaskInfo] = &[
    TaskInfo {
        gym_id: "MiniGrid-ObstructedMaze-1Dlhb-v0",
        alias: Some("O1Dlhb"),
        generator: Generator::ObstructedMaze1D {
            key_in_box: true,
            blocked: true,
        },
    },
    TaskInfo {
        gym_id: "MiniGrid-ObstructedMaze-2Dlh-v0",
        alias: Some("O2Dlh"),
        generator: Generator::ObstructedMaze2D {
            key_in_box: true,
            blocked: false,
        },
    },
    TaskInfo {
        gym_id: "MiniGrid-MultiRoom-N7-S8-v0",
        alias: Some("MN7S8"),
        generator: Generator::MultiRoom {
            min_rooms: 7,
            max_rooms: 7,
            max_room_size: 8,
        },
    },
    TaskInfo {
        gym_id: "MiniGrid-MultiRoom-N12-S10-v0",
        alias: Some("MN12S10"),
        generator: Generator::MultiRoom {
            min_rooms: 12,
            max_rooms: 12,
            max_room_size: 10,
        },
    },
    TaskInfo {
        gym_id: "MiniGrid-Empty-5x5-v0",
        alias: None,
        generator: Generator::Empty { size: 5 },
    },
    TaskInfo {
        gym_id: "MiniGrid-Empty-8x8-v0",
        alias: None,
        generator: Generator::Empty { size: 8 },
    },
    TaskInfo {
        gym_id: "MiniGrid-DoorKey-5x5-v0",
        alias: None,
        generator: Generator::DoorKey { size: 5 },
    },
    TaskInfo {
        gym_id: "MiniGrid-DoorKey-8x8-v0",
        alias: None,
        generator: Generator::DoorKey { size: 8 },
    },
    TaskInfo {
        gym_id: "MiniGrid-KeyCorridorS3R1-v0",
        alias: None,
        generator: Generator::KeyCorridor {
            room_size: 3,
            num_rows: 1,
        },
    },
    TaskInfo {
        gym_id: "MiniGrid-MultiRoom-N2-S4-v0",
        alias: None,
        generator: Generator::MultiRoom {
            min_rooms: 2,
            max_rooms: 2,
            max_room_size: 4,
        },
    },
    TaskInfo {
        gym_id: "MiniGrid-ObstructedMaze-1Dl-v0",
        alias: None,
        generator: Generator::ObstructedMaze1D {
            key_in_box: false,
            blocked: false,
        },
    },
    TaskInfo {
        gym_id: "MiniGrid-ObstructedMaze-1Dlh-v0",
        alias: None,
        generator: Generator::ObstructedMaze1D {
            key_in_box: true,
            blocked: false,
        },
    },
];

/// ObstructedMaze rooms are 6x6 (walls included).
pub const OBSTRUCTED_MAZE_ROOM_SIZE: usize = 6;

/// A task plus the episode length it runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Task {
    pub info: TaskInfo,
    pub max_steps: u32,
}

impl Task {
    /// Every task id this crate knows.
    pub fn all() -> impl Iterator<Item = Task> {
        TASKS.iter().map(|&info| Task {
            info,
            max_steps: info.generator.default_max_steps(),
        })
    }

    /// Looks a task up by gym id (`MiniGrid-DoorKey-5x5-v0`), the id without `MiniGrid-`
    /// and `-v0` (`DoorKey-5x5`), or the paper's alias (`O1Dlhb`); an optional `minigrid:`
    /// prefix is accepted.
    pub fn from_id(id: &str) -> Result<Task, EnvError> {
        let bare = id.strip_prefix("minigrid:").unwrap_or(id);
        let short = |gym_id: &str| {
            gym_id
                .strip_prefix("MiniGrid-")
                .and_then(|rest| rest.strip_suffix("-v0"))
                .map(str::to_owned)
        };
        Task::all()
            .find(|task| {
                task.info.gym_id == bare
                    || task.info.alias == Some(bare)
                    || short(task.info.gym_id).as_deref() == Some(bare)
            })
            .ok_or_else(|| EnvError::UnknownTask(id.to_owned()))
    }

    /// The same task with another time limit (the paper also runs MN12S10 with 480).
    pub fn with_max_steps(self, max_steps: u32) -> Result<Task, EnvError> {
        if max_steps == 0 {
            return Err(EnvError::InvalidOption {
                name: "max_steps".into(),
                reason: "must be at least 1".into(),
            });
        }
        Ok(Task { max_steps, ..self })
    }

    pub fn generator(&self) -> Generator {
        self.info.generator
    }

    /// Grid width and height.
    pub fn grid_size(&self) -> (usize, usize) {
        self.info.generator.grid_size()
    }

    /// Only the Empty envs see through walls.
    pub fn see_through_walls(&self) -> bool {
        matches!(self.info.generator, Generator::Empty { .. })
    }

    /// The short name used in tables and JSON (alias if any, else the gym id).
    pub fn short_name(&self) -> &'static str {
        self.info.alias.unwrap_or(self.info.gym_id)
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.info.gym_id)
    }
}

impl Generator {
    /// docs/MINIGRID.md 3.4.
    pub fn default_max_steps(self) -> u32 {
        let room_area = (OBSTRUCTED_MAZE_ROOM_SIZE * OBSTRUCTED_MAZE_ROOM_SIZE) as u32;
        match self {
            Generator::Empty { size } => 4 * (size * size) as u32,
            Generator::DoorKey { size } => 10 * (size * size) as u32,
            Generator::KeyCorridor { room_size, .. } => 30 * (room_size * room_size) as u32,
            Generator::MultiRoom { max_rooms, .. } => 20 * max_rooms as u32,
            Generator::ObstructedMaze1D { .. } => 4 * 2 * room_area,
            Generator::ObstructedMaze2D { .. } => 4 * 4 * room_area,
        }
    }

    pub fn grid_size(self) -> (usize, usize) {
        let room_grid = |room_size: usize, rows: usize, cols: usize| {
            ((room_size - 1) * cols + 1, (room_size - 1) * rows + 1)
        };
        match self {
            Generator::Empty { size } | Generator::DoorKey { size } => (size, size),
            Generator::KeyCorridor {
                room_size,
                num_rows,
            } => room_grid(room_size, num_rows, 3),
            Generator::MultiRoom { .. } => (25, 25),
            Generator::ObstructedMaze1D { .. } => room_grid(OBSTRUCTED_MAZE_ROOM_SIZE, 1, 2),
            Generator::ObstructedMaze2D { .. } => room_grid(OBSTRUCTED_MAZE_ROOM_SIZE, 3, 3),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_aliases_and_parameters_resolve() {
        let o1 = Task::from_id("O1Dlhb").unwrap();
        assert_eq!(
            o1,
            Task::from_id("MiniGrid-ObstructedMaze-1Dlhb-v0").unwrap()
        );
        assert_eq!((o1.grid_size(), o1.max_steps), ((11, 6), 288));
        let o2 = Task::from_id("ObstructedMaze-2Dlh").unwrap();
        assert_eq!((o2.grid_size(), o2.max_steps), ((16, 16), 576));
        assert_eq!(Task::from_id("MN7S8").unwrap().max_steps, 140);
        assert_eq!(Task::from_id("minigrid:MN12S10").unwrap().max_steps, 240);
        assert_eq!(
            Task::from_id("KeyCorridorS3R1").unwrap().grid_size(),
            (7, 3)
        );
        assert_eq!(Task::from_id("DoorKey-8x8").unwrap().max_steps, 640);
        assert!(matches!(
            Task::from_id("MiniGrid-Nope-v0"),
            Err(EnvError::UnknownTask(_))
        ));
        assert!(Task::from_id("MN12S10").unwrap().with_max_steps(0).is_err());
    }
}
