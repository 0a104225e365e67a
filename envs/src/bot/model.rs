//! The planner's compact model of a MiniGrid level: static terrain plus a small state
//! (agent pose, door states, where each movable object is) that can be hashed and copied
//! cheaply. Transitions mirror `MiniGridEnv::step_action` (docs/MINIGRID.md 3.1); the plan
//! is then executed in the real env, so any divergence shows up as a failed episode.

use crate::minigrid::{
    Action, BoxContents, Cell, Color, DIRECTION_VECTORS, DoorState, Generator, MiniGridEnv,
};

/// Most movable objects (keys, balls, boxes) a level may hold for the planner.
pub const MAX_OBJECTS: usize = 8;
/// Most doors a level may hold for the planner (2 state bits each in a u32).
pub const MAX_DOORS: usize = 16;
/// Most grid cells (cell indices must stay below the location sentinels).
const MAX_CELLS: usize = 4096;

/// Location of an object the agent holds.
pub const CARRIED: u16 = u16::MAX - 1;
/// Location of an object that no longer exists (an empty box toggled away).
pub const GONE: u16 = u16::MAX;
const NO_DOOR: u8 = u8::MAX;

/// What a cell is when no door or movable object is on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Terrain {
    /// Python's `None`: walkable, and the only kind of cell an object can be dropped on.
    Empty,
    Wall,
    /// Walkable but not droppable.
    Floor,
    Goal,
    Lava,
}

/// A movable object as the planner sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Thing {
    Key(Color),
    Ball { color: Color, target: bool },
    Box { contents: BoxContents },
}

/// How the task is won.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// Step onto the goal cell (Empty, DoorKey, MultiRoom).
    ReachGoal,
    /// Pick up the target ball (ObstructedMaze, KeyCorridor).
    PickUpTarget,
}

/// The part of the level that changes. `objects[i]` is a cell index, [`CARRIED`] or [`GONE`];
/// bit i of `opened` says box i has been toggled (it then behaves as its contents).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PlanState {
    pub agent: u16,
    pub dir: u8,
    pub opened: u8,
    pub doors: u32,
    pub objects: [u16; MAX_OBJECTS],
}

/// Why a level cannot be modelled.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Unsupported(pub String);

/// The static part of the level plus the object and door tables.
#[derive(Debug, Clone)]
pub struct World {
    width: usize,
    height: usize,
    terrain: Vec<Terrain>,
    door_at: Vec<u8>,
    door_colors: Vec<Color>,
    things: Vec<Thing>,
    pub objective: Objective,
}

impl World {
    /// Reads the env's full level state.
    pub fn from_env(env: &MiniGridEnv) -> Result<(World, PlanState), Unsupported> {
        let grid = env.grid();
        let (width, height) = (grid.width(), grid.height());
        if width * height > MAX_CELLS {
            return Err(Unsupported(format!(
                "{width}x{height} grid has more than {MAX_CELLS} cells"
            )));
        }
        let objective = match env.task().generator() {
            Generator::ObstructedMaze1D { .. }
            | Generator::ObstructedMaze2D { .. }
            | Generator::KeyCorridor { .. } => Objective::PickUpTarget,
            Generator::Empty { .. } | Generator::DoorKey { .. } | Generator::MultiRoom { .. } => {
                Objective::ReachGoal
            }
        };
        let mut world = World {
            width,
            height,
            terrain: vec![Terrain::Empty; width * height],
            door_at: vec![NO_DOOR; width * height],
            door_colors: Vec::new(),
            things: Vec::new(),
            objective,
        };
        let (ax, ay) = env.agent_pos();
        let mut state = PlanState {
            agent: (ay * width + ax) as u16,
            dir: env.agent_dir(),
            opened: 0,
            doors: 0,
            objects: [GONE; MAX_OBJECTS],
        };
        let add_thing = |world: &mut World, state: &mut PlanState, thing: Thing, location: u16| {
            if world.things.len() == MAX_OBJECTS {
                return Err(Unsupported(format!(
                    "more than {MAX_OBJECTS} movable objects"
                )));
            }
            state.objects[world.things.len()] = location;
            world.things.push(thing);
            Ok(())
        };
        for (index, &cell) in grid.cells().iter().enumerate() {
            match cell {
                Cell::Empty => {}
                Cell::Wall => world.terrain[index] = Terrain::Wall,
                Cell::Floor => world.terrain[index] = Terrain::Floor,
                Cell::Goal => world.terrain[index] = Terrain::Goal,
                Cell::Lava => world.terrain[index] = Terrain::Lava,
                Cell::Door {
                    color,
                    state: door_state,
                } => {
                    let door = world.door_colors.len();
                    if door == MAX_DOORS {
                        return Err(Unsupported(format!("more than {MAX_DOORS} doors")));
                    }
                    world.door_at[index] = door as u8;
                    world.door_colors.push(color);
                    state.doors |= (door_state as u32) << (2 * door);
                }
                other => add_thing(&mut world, &mut state, thing_of(other)?, index as u16)?,
            }
        }
        if !env.carrying().is_empty() {
            add_thing(&mut world, &mut state, thing_of(env.carrying())?, CARRIED)?;
        }
        Ok((world, state))
    }

    fn door_state(state: &PlanState, door: usize) -> DoorState {
        match (state.doors >> (2 * door)) & 3 {
            0 => DoorState::Open,
            1 => DoorState::Closed,
            _ => DoorState::Locked,
        }
    }

    fn set_door(state: &mut PlanState, door: usize, door_state: DoorState) {
        state.doors = (state.doors & !(3 << (2 * door))) | ((door_state as u32) << (2 * door));
    }

    /// What object `i` currently is (a toggled box is its contents).
    fn effective(&self, state: &PlanState, i: usize) -> Option<Thing> {
        match self.things[i] {
            Thing::Box { contents } if state.opened & (1 << i) != 0 => match contents {
                BoxContents::Nothing => None,
                BoxContents::Key(color) => Some(Thing::Key(color)),
                BoxContents::Ball { color, target } => Some(Thing::Ball { color, target }),
            },
            thing => Some(thing),
        }
    }

    fn object_at(&self, state: &PlanState, cell: u16) -> Option<usize> {
        (0..self.things.len()).find(|&i| state.objects[i] == cell)
    }

    fn carried(&self, state: &PlanState) -> Option<usize> {
        (0..self.things.len()).find(|&i| state.objects[i] == CARRIED)
    }

    fn front(&self, state: &PlanState) -> Option<u16> {
        let (dx, dy) = DIRECTION_VECTORS[usize::from(state.dir)];
        let x = (usize::from(state.agent) % self.width) as i32 + dx;
        let y = (usize::from(state.agent) / self.width) as i32 + dy;
        (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| (y as usize * self.width + x as usize) as u16)
    }

    /// The state after `action`, and whether that action wins the episode. `None` when the
    /// action changes nothing or can only hurt: walking into lava, closing a door, picking
    /// up a box (its key is reached by toggling it in place).
    pub fn successor(&self, state: &PlanState, action: Action) -> Option<(PlanState, bool)> {
        let mut next = *state;
        match action {
            Action::Left => next.dir = (state.dir + 3) % 4,
            Action::Right => next.dir = (state.dir + 1) % 4,
            Action::Forward => {
                let front = self.front(state)?;
                let door = self.door_at[usize::from(front)];
                if door != NO_DOOR {
                    if Self::door_state(state, usize::from(door)) != DoorState::Open {
                        return None;
                    }
                } else if self.object_at(state, front).is_some() {
                    return None;
                }
                match self.terrain[usize::from(front)] {
                    Terrain::Wall | Terrain::Lava => return None,
                    Terrain::Goal => {
                        next.agent = front;
                        return Some((next, self.objective == Objective::ReachGoal));
                    }
                    Terrain::Empty | Terrain::Floor => next.agent = front,
                }
            }
            Action::Pickup => {
                let front = self.front(state)?;
                if self.carried(state).is_some() {
                    return None;
                }
                let i = self.object_at(state, front)?;
                let thing = self.effective(state, i)?;
                if matches!(thing, Thing::Box { .. }) {
                    return None;
                }
                next.objects[i] = CARRIED;
                let wins = self.objective == Objective::PickUpTarget
                    && matches!(thing, Thing::Ball { target: true, .. });
                return Some((next, wins));
            }
            Action::Drop => {
                let front = self.front(state)?;
                let i = self.carried(state)?;
                let free = self.terrain[usize::from(front)] == Terrain::Empty
                    && self.door_at[usize::from(front)] == NO_DOOR
                    && self.object_at(state, front).is_none();
                if !free {
                    return None;
                }
                next.objects[i] = front;
            }
            Action::Toggle => {
                let front = self.front(state)?;
                let door = self.door_at[usize::from(front)];
                if door != NO_DOOR {
                    let door = usize::from(door);
                    match Self::door_state(state, door) {
                        DoorState::Open => return None,
                        DoorState::Closed => Self::set_door(&mut next, door, DoorState::Open),
                        DoorState::Locked => {
                            let key = self.carried(state).and_then(|i| self.effective(state, i));
                            if key != Some(Thing::Key(self.door_colors[door])) {
                                return None;
                            }
                            Self::set_door(&mut next, door, DoorState::Open);
                        }
                    }
                } else {
                    let i = self.object_at(state, front)?;
                    if !matches!(self.effective(state, i)?, Thing::Box { .. }) {
                        return None;
                    }
                    next.opened |= 1 << i;
                    if self.effective(&next, i).is_none() {
                        next.objects[i] = GONE;
                    }
                }
            }
            Action::Done => return None,
        }
        Some((next, false))
    }
}

fn thing_of(cell: Cell) -> Result<Thing, Unsupported> {
    match cell {
        Cell::Key { color } => Ok(Thing::Key(color)),
        Cell::Ball { color, target } => Ok(Thing::Ball { color, target }),
        Cell::Box { contents, .. } => Ok(Thing::Box { contents }),
        other => Err(Unsupported(format!("{other:?} is not a movable object"))),
    }
}
