//! The mission string minigrid 3.2.0 puts in every observation (docs/MINIGRID.md 2.4). The
//! port's step logic never needs it; the Python bindings (`python/`) return it so their
//! observations equal minigrid's.

use super::env::MiniGridEnv;
use super::object::{BoxContents, Cell, Color};
use super::task::Generator;

impl MiniGridEnv {
    /// The current level's mission. Constant per task except the pick-up tasks, whose
    /// mission names the target ball's colour (random in KeyCorridor); call it after a reset
    /// (before one, a pick-up task has no target yet and names blue, ObstructedMaze's colour).
    pub fn mission(&self) -> String {
        match self.task.generator() {
            Generator::Empty { .. } => "get to the green goal square".into(),
            Generator::DoorKey { .. } => {
                "use the key to open the door and then get to the goal".into()
            }
            Generator::MultiRoom { .. } => "traverse the rooms to get to the goal".into(),
            Generator::KeyCorridor { .. }
            | Generator::ObstructedMaze1D { .. }
            | Generator::ObstructedMaze2D { .. } => {
                let color = self.target_ball_color().unwrap_or(Color::Blue);
                format!("pick up the {} ball", color.name())
            }
        }
    }

    /// Colour of the ball whose pickup ends the episode: on the grid, in a box, or carried.
    fn target_ball_color(&self) -> Option<Color> {
        let target = |cell: &Cell| match *cell {
            Cell::Ball {
                color,
                target: true,
            }
            | Cell::Box {
                contents:
                    BoxContents::Ball {
                        color,
                        target: true,
                    },
                ..
            } => Some(color),
            _ => None,
        };
        target(&self.carrying).or_else(|| self.grid.cells().iter().find_map(target))
    }
}

#[cfg(test)]
mod tests {
    use super::super::{ActionOrder, RngKind, Task};
    use super::*;

    fn mission_after_reset(task: &str, seed: u64) -> String {
        let task = Task::from_id(task).unwrap();
        let mut env = MiniGridEnv::new(task, RngKind::Numpy, ActionOrder::Upstream);
        env.reset(seed).unwrap();
        env.mission()
    }

    #[test]
    fn missions_name_the_task_and_the_target_colour() {
        assert_eq!(mission_after_reset("O1Dlhb", 3), "pick up the blue ball");
        assert_eq!(mission_after_reset("O2Dlh", 3), "pick up the blue ball");
        assert_eq!(
            mission_after_reset("MN7S8", 3),
            "traverse the rooms to get to the goal"
        );
        assert_eq!(
            mission_after_reset("Empty-5x5", 0),
            "get to the green goal square"
        );
        assert_eq!(
            mission_after_reset("DoorKey-5x5", 0),
            "use the key to open the door and then get to the goal"
        );
        // KeyCorridor draws the ball's colour: over a few levels more than one appears, and
        // each is the colour of the target ball on the grid.
        let colours: std::collections::HashSet<String> = (0..20)
            .map(|seed| mission_after_reset("KeyCorridorS3R1", seed))
            .collect();
        assert!(colours.len() > 1, "{colours:?}");
        assert!(colours.iter().all(|m| m.starts_with("pick up the ")));
    }
}
