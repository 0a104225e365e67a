//! One MiniGrid environment: seeded reset, `step` exactly as minigrid 3.2.0 (spec 3), and a
//! public read API over the full level state (for the expert bot and diagnosis).

use super::action::{Action, ActionOrder, NUM_ACTIONS};
use super::generate::{self, Builder, MultiRoomScratch, UNPLACED};
use super::grid::Grid;
use super::object::{Cell, DoorState};
use super::observation::{DIRECTION_VECTORS, IMAGE_BYTES, render_image};
use super::rng::{LevelRng, RngKind};
use super::task::{Generator, Task};
use crate::EnvError;

/// What one step returned besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// `1 - 0.9 * step_count / max_steps` on success, else 0.
    pub reward: f64,
    /// Ended by the task (goal reached, target picked up, lava).
    pub terminated: bool,
    /// `step_count` reached `max_steps` (can coincide with `terminated`).
    pub truncated: bool,
}

/// A MiniGrid level and its agent.
#[derive(Debug, Clone)]
pub struct MiniGridEnv {
    pub(super) task: Task,
    rng_kind: RngKind,
    action_order: ActionOrder,
    rng: LevelRng,
    /// The stream has been seeded at least once (so an unseeded reset can continue it).
    seeded: bool,
    pub(super) grid: Grid,
    pub(super) agent_pos: (usize, usize),
    pub(super) agent_dir: u8,
    pub(super) carrying: Cell,
    pub(super) step_count: u32,
    multi_room: MultiRoomScratch,
}

impl MiniGridEnv {
    /// An env that must be `reset` before it is stepped.
    pub fn new(task: Task, rng_kind: RngKind, action_order: ActionOrder) -> Self {
        let (width, height) = task.grid_size();
        Self {
            task,
            rng_kind,
            action_order,
            rng: LevelRng::new(rng_kind, 0),
            seeded: false,
            grid: Grid::new(width, height),
            agent_pos: (0, 0),
            agent_dir: 0,
            carrying: Cell::Empty,
            step_count: 0,
            multi_room: MultiRoomScratch::default(),
        }
    }

    /// `env.reset(seed=seed)` (numpy) or `env.seed(seed); env.reset()` (gym021).
    pub fn reset(&mut self, seed: u64) -> Result<(), EnvError> {
        self.rng.reseed(self.rng_kind, seed);
        self.seeded = true;
        self.generate(Some(seed))
    }

    /// `env.reset()` without a seed: the next level of the current stream. Python would
    /// seed from OS entropy on first use; here a seeded reset must come first.
    pub fn reset_unseeded(&mut self) -> Result<(), EnvError> {
        if !self.seeded {
            return Err(EnvError::InvalidOption {
                name: "seed".into(),
                reason: "the first reset of a MiniGrid env needs a seed".into(),
            });
        }
        self.generate(None)
    }

    fn generate(&mut self, seed: Option<u64>) -> Result<(), EnvError> {
        self.grid.clear();
        let mut builder = Builder {
            grid: &mut self.grid,
            rng: &mut self.rng,
            agent_pos: UNPLACED,
            agent_dir: 0,
        };
        let generated =
            generate::generate(self.task.generator(), &mut builder, &mut self.multi_room);
        let (pos, dir) = (builder.agent_pos, builder.agent_dir);
        generated.map_err(|failure| EnvError::LevelGeneration {
            task: self.task.info.gym_id.to_owned(),
            seed,
            reason: failure.0.to_owned(),
        })?;
        self.agent_pos = (pos.0 as usize, pos.1 as usize);
        self.agent_dir = dir;
        self.carrying = Cell::Empty;
        self.step_count = 0;
        Ok(())
    }

    /// Steps with an action index in this env's action order.
    pub fn step(&mut self, action: u8) -> Result<StepOutcome, EnvError> {
        let decoded = self
            .action_order
            .decode(action)
            .ok_or(EnvError::ActionOutOfRange {
                env_index: 0,
                action,
                num_actions: NUM_ACTIONS,
            })?;
        Ok(self.step_action(decoded))
    }

    /// `MiniGridEnv.step` plus the ObstructedMaze/KeyCorridor target-pickup rule.
    pub fn step_action(&mut self, action: Action) -> StepOutcome {
        self.step_count += 1;
        let mut outcome = StepOutcome {
            reward: 0.0,
            terminated: false,
            truncated: false,
        };
        let (dx, dy) = DIRECTION_VECTORS[usize::from(self.agent_dir)];
        let front = (self.agent_pos.0 as i32 + dx, self.agent_pos.1 as i32 + dy);
        let front_cell = self.grid.get_or_wall(front.0, front.1);
        // Only in-grid cells are ever written (out-of-grid reads as wall, which never changes).
        let front_index = (front.0 as usize, front.1 as usize);

        match action {
            Action::Left => self.agent_dir = (self.agent_dir + 3) % 4,
            Action::Right => self.agent_dir = (self.agent_dir + 1) % 4,
            Action::Forward => {
                if front_cell.can_overlap() {
                    self.agent_pos = front_index;
                }
                match front_cell {
                    Cell::Goal => {
                        outcome.terminated = true;
                        outcome.reward = self.success_reward();
                    }
                    Cell::Lava => outcome.terminated = true,
                    _ => {}
                }
            }
            Action::Pickup => {
                if front_cell.can_pickup() && self.carrying.is_empty() {
                    self.carrying = front_cell;
                    self.grid.set(front_index.0, front_index.1, Cell::Empty);
                }
            }
            Action::Drop => {
                if front_cell.is_empty() && !self.carrying.is_empty() {
                    self.grid.set(front_index.0, front_index.1, self.carrying);
                    self.carrying = Cell::Empty;
                }
            }
            Action::Toggle => {
                if let Some(toggled) = self.toggled(front_cell) {
                    self.grid.set(front_index.0, front_index.1, toggled);
                }
            }
            Action::Done => {}
        }

        if self.step_count >= self.task.max_steps {
            outcome.truncated = true;
        }
        // Python compares the carried object with the target by identity, even when it was
        // picked up on an earlier step.
        if action == Action::Pickup
            && self.has_pickup_target()
            && matches!(self.carrying, Cell::Ball { target: true, .. })
        {
            outcome.reward = self.success_reward();
            outcome.terminated = true;
        }
        outcome
    }

    /// What the front cell becomes when toggled, if anything changes.
    fn toggled(&self, cell: Cell) -> Option<Cell> {
        match cell {
            Cell::Door {
                color,
                state: DoorState::Locked,
            } => (self.carrying == Cell::Key { color }).then_some(Cell::Door {
                color,
                state: DoorState::Open,
            }),
            Cell::Door {
                color,
                state: DoorState::Open,
            } => Some(Cell::Door {
                color,
                state: DoorState::Closed,
            }),
            Cell::Door {
                color,
                state: DoorState::Closed,
            } => Some(Cell::Door {
                color,
                state: DoorState::Open,
            }),
            Cell::Box { contents, .. } => Some(Cell::from(contents)),
            _ => None,
        }
    }

    fn has_pickup_target(&self) -> bool {
        matches!(
            self.task.generator(),
            Generator::ObstructedMaze1D { .. }
                | Generator::ObstructedMaze2D { .. }
                | Generator::KeyCorridor { .. }
        )
    }

    /// `_reward()`, evaluated in Python's order so it is bit-identical.
    fn success_reward(&self) -> f64 {
        1.0 - 0.9 * (f64::from(self.step_count) / f64::from(self.task.max_steps))
    }

    /// Writes the current observation image (`[x][y][c]`, 147 bytes).
    pub fn write_image(&self, out: &mut [u8; IMAGE_BYTES]) {
        render_image(
            &self.grid,
            self.agent_pos,
            self.agent_dir,
            self.carrying,
            self.task.see_through_walls(),
            out,
        );
    }

    /// The current observation image.
    pub fn image(&self) -> [u8; IMAGE_BYTES] {
        let mut out = [0u8; IMAGE_BYTES];
        self.write_image(&mut out);
        out
    }

    pub fn task(&self) -> &Task {
        &self.task
    }

    pub fn rng_kind(&self) -> RngKind {
        self.rng_kind
    }

    pub fn action_order(&self) -> ActionOrder {
        self.action_order
    }

    /// The full level: every cell including door states and box contents.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// (x, y), x to the right, y down.
    pub fn agent_pos(&self) -> (usize, usize) {
        self.agent_pos
    }

    /// The observation's `direction`: 0 east, 1 south, 2 west, 3 north.
    pub fn agent_dir(&self) -> u8 {
        self.agent_dir
    }

    /// The carried object (`Cell::Empty` when the hands are empty).
    pub fn carrying(&self) -> Cell {
        self.carrying
    }

    /// The cell the agent faces (out of the grid reads as wall).
    pub fn front_pos(&self) -> (i32, i32) {
        let (dx, dy) = DIRECTION_VECTORS[usize::from(self.agent_dir)];
        (self.agent_pos.0 as i32 + dx, self.agent_pos.1 as i32 + dy)
    }

    pub fn step_count(&self) -> u32 {
        self.step_count
    }

    pub fn max_steps(&self) -> u32 {
        self.task.max_steps
    }
}
